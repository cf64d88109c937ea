// The one definition of the 1x1 specializations declared in scalar_range_filter.h (libmrpt-math
// instantiates fixed-size element-wise ops only for a few sizes, not 1x1).
#include "uwb_novelty_ekf/filters/scalar_range_filter.h"

namespace mrpt::math
{
template <>
void MatrixVectorBase<double, CMatrixFixed<double, 1, 1>>::impl_op_selfsubs(
    const CMatrixFixed<double, 1, 1>& m2)
{
  mvbDerived()(0, 0) -= m2(0, 0);
}

template <>
void MatrixVectorBase<double, CMatrixFixed<double, 1, 1>>::impl_op_selfadd(const CMatrixFixed<double, 1, 1>& m2)
{
  mvbDerived()(0, 0) += m2(0, 0);
}
}  // namespace mrpt::math
