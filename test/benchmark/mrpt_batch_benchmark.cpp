// What one MRPT CKalmanFilterCapable iteration costs with a 4-state constant-velocity model:
// six scalar iterations in MRPT's generic update (kfEKFNaive) and in its scalar-at-a-time
// one (kfEKFAlaDavison, what RangeEkf runs), one iteration with a fixed observation size
// of 6 or 8 (the whitened, zero-padded batch formulation once proposed), and a
// prediction alone. The models are trivial, so the figures are MRPT's own overhead.
#include "uwb_novelty_ekf/filters/scalar_range_filter.h"  // the lazy MRPT_LOG_DEBUG and the 1x1 instantiation

#include <benchmark/benchmark.h>

// libmrpt-math has no instantiation of the in-place subtraction for these sizes either.
namespace mrpt::math
{
template <>
void MatrixVectorBase<double, CMatrixFixed<double, 6, 1>>::impl_op_selfsubs(const CMatrixFixed<double, 6, 1>& m2)
{
  for (int i = 0; i < 6; ++i)
    mvbDerived()(i, 0) -= m2(i, 0);
}
template <>
void MatrixVectorBase<double, CMatrixFixed<double, 8, 1>>::impl_op_selfsubs(const CMatrixFixed<double, 8, 1>& m2)
{
  for (int i = 0; i < 8; ++i)
    mvbDerived()(i, 0) -= m2(i, 0);
}
}  // namespace mrpt::math

namespace
{
template <std::size_t O>
class ConstantVelocityKf : public mrpt::bayes::CKalmanFilterCapable<4, O, 0, 1>
{
  using Base = mrpt::bayes::CKalmanFilterCapable<4, O, 0, 1>;

public:
  ConstantVelocityKf(mrpt::bayes::TKFMethod method, bool observe) : observe_(observe)
  {
    this->KF_options.method = method;
    this->KF_options.enable_profiler = false;
    this->KF_options.use_analytic_transition_jacobian = true;
    this->KF_options.use_analytic_observation_jacobian = true;
    this->m_xkk.resize(4);
    this->m_pkk.setSize(4, 4);
    this->m_pkk.setIdentity();
    for (int i = 0; i < 4; ++i)
      this->m_xkk[i] = 1.0;
  }
  void iterate() { this->runOneKalmanIteration(); }

protected:
  void OnGetAction(typename Base::KFArray_ACT& u) const override { u[0] = 0.1; }
  void OnTransitionModel(const typename Base::KFArray_ACT& u, typename Base::KFArray_VEH& x, bool& skip) const override
  {
    x[0] += x[2] * u[0];
    x[1] += x[3] * u[0];
    skip = false;
  }
  void OnTransitionJacobian(typename Base::KFMatrix_VxV& F) const override
  {
    F.setIdentity();
    F(0, 2) = F(1, 3) = 0.1;
  }
  void OnTransitionNoise(typename Base::KFMatrix_VxV& Q) const override
  {
    Q.setIdentity();
    Q *= 1e-3;
  }
  void OnGetObservationNoise(typename Base::KFMatrix_OxO& R) const override { R.setIdentity(); }
  void OnGetObservationsAndDataAssociation(typename Base::vector_KFArray_OBS& z, std::vector<int>& da,
                                           const typename Base::vector_KFArray_OBS&, const typename Base::KFMatrix&,
                                           const std::vector<size_t>&, const typename Base::KFMatrix_OxO&) override
  {
    z.clear();
    da.clear();
    if (!observe_)
      return;
    typename Base::KFArray_OBS o;
    for (std::size_t i = 0; i < O; ++i)
      o[i] = 1.0 + 0.01 * static_cast<double>(i);
    z.push_back(o);
  }
  void OnObservationModel(const std::vector<size_t>&, typename Base::vector_KFArray_OBS& p) const override
  {
    p.resize(1);
    for (std::size_t i = 0; i < O; ++i)
      p[0][i] = this->m_xkk[i % 2];
  }
  void OnObservationJacobians(size_t, typename Base::KFMatrix_OxV& H, typename Base::KFMatrix_OxF&) const override
  {
    H.setZero();
    for (std::size_t i = 0; i < O; ++i)
      H(i, i % 2) = 1.0;
  }

private:
  bool observe_;
};

// Method: MRPT's TKFMethod (kfEKFNaive = 0, kfEKFAlaDavison = 1); Observe = false runs
// the prediction alone (no observation returned).
template <std::size_t O, int Iterations, int Method = mrpt::bayes::kfEKFNaive, bool Observe = true>
void BM_MrptIterationsPerMessage(benchmark::State& state)
{
  ConstantVelocityKf<O> kf(static_cast<mrpt::bayes::TKFMethod>(Method), Observe);
  for (auto _ : state)
    for (int i = 0; i < Iterations; ++i)
      kf.iterate();
}
}  // namespace

BENCHMARK_TEMPLATE(BM_MrptIterationsPerMessage, 1, 6)->Repetitions(15)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_MrptIterationsPerMessage, 6, 1)->Repetitions(15)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_MrptIterationsPerMessage, 8, 1)->Repetitions(15)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_MrptIterationsPerMessage, 1, 6, mrpt::bayes::kfEKFAlaDavison)->Repetitions(15)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_MrptIterationsPerMessage, 1, 1, mrpt::bayes::kfEKFNaive, false)->Repetitions(15)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond);
