// An exponential running mean of one anchor's values over time, for the stages that
// remember an anchor's recent past (the smoothed score, the innovation agreement's memory,
// the consistency check's mean NIS).
#pragma once

namespace uwb_novelty_ekf
{
struct RunningMean
{
  bool valid = false;
  double value = 0.0, stamp = 0.0;

  /// Moves to `stamp` with time constant `tau` and returns the weight a new value gets
  /// (1 - exp(-dt / tau)); the first value, a clock jump or a silence longer than 10 tau
  /// restarts the mean at `restart` (weight 0).
  double advance(double stamp, double tau, double restart);
  /// Moves to `stamp` and returns the weight 2 / (count + 1) of an exponential mean over
  /// about `count` values (the same equivalent number of samples at any rate); the first
  /// value or a clock jump restarts the mean at `restart` (weight 0).
  double advanceByCount(double stamp, double count, double restart);
};
}  // namespace uwb_novelty_ekf
