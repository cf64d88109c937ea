# What the filter made of one UwbRanges message (one entry per input range, input order).
# Fields that could not be computed for a rejected range (e.g. an unknown anchor) are NaN.
std_msgs/Header header
string[] anchor_ids
float64[] ranges          # raw input ranges (m)
float64[] reconstructed   # autoencoder reconstruction, de-normalised (m)
float64[] scores          # novelty score per anchor (normalised units)
float64[] variances       # measurement variance used (m^2)
float64[] biases          # bias subtracted from the range (m)
bool[] used               # false where the range was rejected (gate, invalid, stale)
