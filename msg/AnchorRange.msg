# One tag-to-anchor range.
string anchor_id      # matches an id in the anchor configuration
float64 range         # metres, raw (as measured, no correction applied)
