# ErrorEstimates.msg: the persistent errors the filter carries as states (issue 30), on
# uwb/error_estimates with each estimate, only while the configuration models one of them
# (range_error_sigma > 0, or the odometry errors' priors > 0 with motion_model odometry).
std_msgs/Header header            # stamp = the estimate's (the same as uwb/odometry's); frame_id = the world frame

# Per anchor, in the configuration's order (the autoencoder's inputs), every anchor:
string[] anchor_ids
# m, the anchor's persistent range error (multipath, antenna pattern, a lasting NLoS path;
# a first-order Gauss-Markov state, range_error_sigma / range_error_time_constant), on top
# of its calibrated error model: its range, corrected by anchor_bias and anchor_scale, is
# this much longer than the distance. NaN where range_error_estimated is false.
float64[] range_error
# m, the standard deviation of range_error (the square root of the filter's variance, not
# scaled by covariance_scaling); its prior is range_error_sigma. NaN where not estimated.
float64[] range_error_sd
# false: the anchor has no state (not heard since the error states were switched on, or
# not for 5 x range_error_time_constant: its state then left the filter, back at its prior)
bool[] range_error_estimated

# The wheel odometry's own errors (motion_model odometry, once it drives the filter, with
# odometry_scale_sigma, odometry_turn_scale_sigma or odometry_drift_sigma > 0): the
# odometry's travel is (1 + distance_scale) x the true travel, its turn (1 + turn_scale)
# x the true turn + heading_drift x dt. The six values are NaN while this is false, and a
# component's two NaN when its prior sd is 0 (not modelled beside the others).
bool odometry_errors_estimated
float64 distance_scale            # dimensionless (0.02: the odometry reports 2 % more distance than driven)
float64 distance_scale_sd         # dimensionless, its standard deviation
float64 turn_scale                # dimensionless (0.01: the odometry reports 1 % more turn than turned)
float64 turn_scale_sd             # dimensionless, its standard deviation
float64 heading_drift             # rad/s, the odometry's heading drift (a yaw-rate bias)
float64 heading_drift_sd          # rad/s, its standard deviation
