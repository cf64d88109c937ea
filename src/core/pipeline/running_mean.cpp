#include "uwb_novelty_ekf/pipeline/running_mean.h"

#include <cmath>

namespace uwb_novelty_ekf
{
double RunningMean::advance(double now, double tau, double restart)
{
  const double dt = now - stamp;
  stamp = now;
  if (!valid || !(dt >= 0.0) || dt > 10.0 * tau)
  {
    *this = RunningMean{true, restart, now};
    return 0.0;
  }
  return 1.0 - std::exp(-dt / tau);
}

double RunningMean::advanceByCount(double now, double count, double restart)
{
  const double dt = now - stamp;
  stamp = now;
  if (!valid || !(dt >= 0.0))
  {
    *this = RunningMean{true, restart, now};
    return 0.0;
  }
  return 2.0 / (count + 1.0);
}
}  // namespace uwb_novelty_ekf
