#include "uwb_novelty_ekf/errors.h"
#include "uwb_novelty_ekf/novelty/novelty_mapping.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

using namespace uwb_novelty_ekf;

namespace
{
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}

TEST(VarianceMapping, DefaultsAtAndBetweenBreakpoints)
{
  const NoveltyMappingParams p;  // nominal 0.025 -> 0.001, saturation 0.10 -> 0.1
  EXPECT_DOUBLE_EQ(varianceFromScore(p, 0.0), 0.001);
  EXPECT_DOUBLE_EQ(varianceFromScore(p, 0.025), 0.001);
  // Midpoint of the ramp: 0.001 + 0.5 * 0.099.
  EXPECT_NEAR(varianceFromScore(p, 0.0625), 0.0505, 1e-15);
  // A quarter of the way: 0.001 + 0.25 * 0.099.
  EXPECT_NEAR(varianceFromScore(p, 0.04375), 0.02575, 1e-15);
  EXPECT_DOUBLE_EQ(varianceFromScore(p, 0.10), 0.1);
  EXPECT_DOUBLE_EQ(varianceFromScore(p, 3.0), 0.1);
  EXPECT_DOUBLE_EQ(varianceFromScore(p, kNaN), 0.1);
  EXPECT_DOUBLE_EQ(varianceFromScore(p, std::numeric_limits<double>::infinity()), 0.1);
}

TEST(VarianceMapping, CustomBreakpoints)
{
  NoveltyMappingParams p;
  p.score_nominal = 0.1;
  p.score_saturation = 0.3;
  p.variance_min = 0.01;
  p.variance_max = 0.05;
  EXPECT_DOUBLE_EQ(varianceFromScore(p, 0.05), 0.01);
  EXPECT_NEAR(varianceFromScore(p, 0.2), 0.03, 1e-15);
  EXPECT_DOUBLE_EQ(varianceFromScore(p, 0.35), 0.05);
}

TEST(BiasMapping, PaperCoefficients)
{
  const NoveltyMappingParams p;  // m = 0.885, q = 0.115, max 0.5
  EXPECT_DOUBLE_EQ(biasFromScore(p, 0.0), 0.115);
  EXPECT_NEAR(biasFromScore(p, 0.1), 0.2035, 1e-15);
  EXPECT_NEAR(biasFromScore(p, 0.4), 0.469, 1e-15);
  // Saturation where 0.885 e + 0.115 = 0.5, i.e. e = 0.43503
  EXPECT_NEAR(biasFromScore(p, 0.385 / 0.885), 0.5, 1e-15);
  EXPECT_DOUBLE_EQ(biasFromScore(p, 0.5), 0.5);
  EXPECT_DOUBLE_EQ(biasFromScore(p, 10.0), 0.5);
  EXPECT_DOUBLE_EQ(biasFromScore(p, kNaN), 0.5);
}

TEST(MappingParams, ValidationNamesTheParameter)
{
  auto errorFor = [](auto mutate) {
    PipelineParams p;
    mutate(p.mapping);
    try
    {
      p.validate();
    }
    catch (const ConfigError& e)
    {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_EQ(errorFor([](NoveltyMappingParams&) {}), "");
  EXPECT_EQ(errorFor([](NoveltyMappingParams& p) { p.score_saturation = 0.02; }).rfind("score_saturation", 0), 0u);
  EXPECT_EQ(errorFor([](NoveltyMappingParams& p) { p.score_nominal = -0.1; }).rfind("score_nominal", 0), 0u);
  EXPECT_EQ(errorFor([](NoveltyMappingParams& p) { p.variance_min = 0.0; }).rfind("variance_min", 0), 0u);
  EXPECT_EQ(errorFor([](NoveltyMappingParams& p) { p.variance_max = 0.0005; }).rfind("variance_max", 0), 0u);
  EXPECT_EQ(errorFor([](NoveltyMappingParams& p) { p.bias_max = -1.0; }).rfind("bias_max", 0), 0u);
  EXPECT_EQ(errorFor([](NoveltyMappingParams& p) { p.bias_slope = kNaN; }).rfind("bias_slope", 0), 0u);
}
