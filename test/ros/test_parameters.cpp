// The ROS layer's parameter adapter, without a master: dynamic_reconfigure's view of the
// core's schema (ranges, defaults, copies by key) and the model path rules.
#include "uwb_novelty_ekf/errors.h"
#include "uwb_novelty_ekf/ros/parameters.h"

#include <gtest/gtest.h>

#include <algorithm>

using namespace uwb_novelty_ekf;

namespace
{
using DoubleParam = NoveltyEkfConfig::ParamDescription<double>;

std::vector<boost::shared_ptr<const DoubleParam>> numericEntries()
{
  std::vector<boost::shared_ptr<const DoubleParam>> out;
  for (const auto& d : NoveltyEkfConfig::__getParamDescriptions__())
    if (const auto number = boost::dynamic_pointer_cast<const DoubleParam>(d))
      out.push_back(number);
  return out;
}
}  // namespace

TEST(ReconfigureSchema, EveryNumericEntryIsACoreParameterWithTheCoresBoundsAndDefault)
{
  const auto entries = numericEntries();
  ASSERT_GE(entries.size(), 14u);
  const NoveltyEkfConfig lo = reconfigureBound(false), hi = reconfigureBound(true);
  const NoveltyEkfConfig& dflt = NoveltyEkfConfig::__getDefault__();
  const PipelineParams core_defaults;
  for (const auto& d : entries)
  {
    SCOPED_TRACE(d->name);
    const ScalarParameter* p = findScalarParameter(d->name);
    ASSERT_NE(p, nullptr) << "cfg/NoveltyEkf.cfg has a parameter the core does not know";
    EXPECT_EQ(lo.*(d->field), p->min);
    EXPECT_EQ(hi.*(d->field), p->max);
    EXPECT_DOUBLE_EQ(dflt.*(d->field), p->get(core_defaults)) << "the .cfg's default differs from the core's";
    EXPECT_EQ(static_cast<int>(d->level), p->level) << "the .cfg's level differs from the core table's";
    const std::string unit = *p->unit ? std::string(" [") + p->unit + "]" : std::string();
    EXPECT_EQ(d->description, p->doc + unit) << "the .cfg's description differs from the core table's";
    // The .cfg itself declares no range: the server must never clamp a request.
    EXPECT_EQ(NoveltyEkfConfig::__getMax__().*(d->field), std::numeric_limits<double>::infinity());
    EXPECT_EQ(NoveltyEkfConfig::__getMin__().*(d->field), -std::numeric_limits<double>::infinity());
  }
  EXPECT_EQ(dflt.mode, toString(core_defaults.mode));
  // And every reconfigurable key of the table is in the .cfg.
  for (const ScalarParameter& p : scalarParameters())
  {
    const bool in_cfg = std::any_of(entries.begin(), entries.end(), [&](const auto& d) { return d->name == p.key; });
    EXPECT_EQ(in_cfg, p.level != kNotReconfigurable) << p.key << ": in cfg/NoveltyEkf.cfg exactly when reconfigurable";
  }
}

TEST(ReconfigureSchema, CopiesByKeyRoundTrip)
{
  PipelineParams p;
  p.mode = FilterMode::kStatic;
  p.ekf.accel_noise_density = 1.25;
  p.mapping.variance_max = 0.7;
  p.recovery_timeout = 3.5;
  p.static_bias = -0.05;
  NoveltyEkfConfig cfg;
  toReconfigure(p, cfg);
  EXPECT_EQ(cfg.mode, "static");
  EXPECT_DOUBLE_EQ(cfg.accel_noise_density, 1.25);
  EXPECT_DOUBLE_EQ(cfg.variance_max, 0.7);
  cfg.gate_threshold = 9.0;
  const PipelineParams back = fromReconfigure(cfg, PipelineParams{});
  EXPECT_EQ(back.mode, FilterMode::kStatic);
  EXPECT_DOUBLE_EQ(back.ekf.accel_noise_density, 1.25);
  EXPECT_DOUBLE_EQ(back.mapping.variance_max, 0.7);
  EXPECT_DOUBLE_EQ(back.recovery_timeout, 3.5);
  EXPECT_DOUBLE_EQ(back.static_bias, -0.05);
  EXPECT_DOUBLE_EQ(back.ekf.gate_threshold, 9.0);
  // An out-of-range request is copied as it is (no clamping) and then refused by the core.
  cfg.accel_noise_density = 2e6;
  EXPECT_THROW(fromReconfigure(cfg, PipelineParams{}).validate(), ConfigError);
  cfg.mode = "fast";
  EXPECT_THROW(fromReconfigure(cfg, PipelineParams{}), ConfigError);
}

TEST(ModelPath, AbsoluteKeptRelativeAndMalformedRefusedNamingTheParameter)
{
  EXPECT_EQ(resolveModelPath("/opt/site/model.onnx", "~model"), "/opt/site/model.onnx");
  EXPECT_EQ(resolveModelPath("", "~model"), "");
  for (const std::string bad : {"models/site.onnx", "./site.onnx", "package://", "package://uwb_novelty_ekf",
                                "package:///models/x.onnx", "package://no_such_package_here/x.onnx"})
  {
    try
    {
      resolveModelPath(bad, "/robot/novelty_ekf/model");
      ADD_FAILURE() << "accepted " << bad;
    }
    catch (const ConfigError& e)
    {
      EXPECT_EQ(std::string(e.what()).rfind("/robot/novelty_ekf/model: '" + bad + "'", 0), 0u) << e.what();
    }
  }
}
