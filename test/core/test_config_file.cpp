#include "uwb_novelty_ekf/configuration/config_file.h"
#include "uwb_novelty_ekf/errors.h"

#include "test_helpers.h"

#include <gtest/gtest.h>

#include <filesystem>

using namespace uwb_novelty_ekf;

namespace
{
const std::string kAnchors =
    "anchors:\n"
    "  - {id: \"A0\", position: [0.0, 0.0, 1.5]}\n"
    "  - {id: \"A1\", position: [6.0, 0.0, 1.5]}\n"
    "  - {id: \"A2\", position: [6.0, 3.0, 1.5]}\n";

std::string errorOf(const std::string& yaml)
{
  try
  {
    parseConfig(yaml, "cfg.yaml", "/base");
  }
  catch (const ConfigError& e)
  {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(ConfigFile, ReadsTheTestConfiguration)
{
  const Config c = test::testConfig();
  EXPECT_EQ(c.world_frame, "map");
  EXPECT_EQ(c.base_frame, "base_link");
  EXPECT_EQ(c.anchors.size(), 6u);
  EXPECT_EQ(c.anchors[4].id, "A4");
  EXPECT_DOUBLE_EQ(c.anchors[4].position.z(), 2.1);
  EXPECT_DOUBLE_EQ(c.params.ekf.tag_height, 0.30);
  EXPECT_EQ(c.params.mode, FilterMode::kNoveltyFull);
  EXPECT_EQ(c.model, test::dataPath("test_autoencoder.onnx"));  // relative to the file
  EXPECT_NO_THROW(makePipeline(c));
}

TEST(ConfigFile, DefaultsWhenKeysAreAbsent)
{
  const Config c = parseConfig(kAnchors, "cfg.yaml", "/base");
  const PipelineParams defaults;
  EXPECT_EQ(c.params.mode, FilterMode::kNoveltyFull);
  EXPECT_DOUBLE_EQ(c.params.static_variance, 0.01);
  EXPECT_DOUBLE_EQ(c.params.mapping.bias_slope, 0.885);
  EXPECT_DOUBLE_EQ(c.params.ekf.gate_threshold, defaults.ekf.gate_threshold);
  EXPECT_TRUE(c.model.empty());
  EXPECT_EQ(c.odom_frame, "odom");  // REP-105: world -> odom by default
  EXPECT_EQ(c.base.tag_offset, Eigen::Vector2d::Zero());
  EXPECT_EQ(c.node.input_type, "uwb_ranges");
}

TEST(ConfigFile, EveryNumericNodeOptionIsReadAndBoundedByItsTable)
{
  for (const NodeParameter& p : nodeParameters())
  {
    SCOPED_TRACE(p.key);
    const std::string key = p.key;
    // input_error_timeout must stay at or above input_timeout.
    const std::string context = key == "input_timeout" ? "input_error_timeout: 1e6\n"
                                : key == "input_error_timeout" ? "input_timeout: 1e-3\n" : "";
    auto parse = [&](double v) {
      char text[64];
      std::snprintf(text, sizeof text, p.integer ? "%s: %.0f\n" : "%s: %.17g\n", p.key, v);
      return parseConfig(kAnchors + context + text, "cfg.yaml", "/base");
    };
    EXPECT_DOUBLE_EQ(p.get(parse(p.min).node), p.min);
    EXPECT_DOUBLE_EQ(p.get(parse(p.max).node), p.max);
    EXPECT_GE(p.defaultValue(), p.min);
    EXPECT_LE(p.defaultValue(), p.max);
    for (double outside : {p.min - 1.0, p.max + 1.0})
      try
      {
        parse(outside);
        ADD_FAILURE() << "accepted " << outside;
      }
      catch (const ConfigError& e)
      {
        EXPECT_NE(std::string(e.what()).find(key + ": must be in ["), std::string::npos) << e.what();
      }
  }
}

TEST(ConfigFile, EveryScalarParameterIsReadAndBoundedByItsTable)
{
  // The table is what dynamic_reconfigure's ranges are made of: each bound itself is
  // accepted, anything beyond it refused with a message naming the key.
  for (const ScalarParameter& p : scalarParameters())
  {
    SCOPED_TRACE(p.key);
    const std::string key = p.key;
    // score_saturation must stay above score_nominal, variance_max above variance_min.
    std::string context;
    if (key == "score_saturation")
      context = "score_nominal: 0\n";
    if (key == "score_nominal")
      context = "score_saturation: 1e6\n";
    if (key == "variance_max")
      context = "variance_min: 1e-9\n";
    if (key == "variance_min")
      context = "variance_max: 1e6\n";
    auto parse = [&](double v) {
      char text[64];
      std::snprintf(text, sizeof text, "%s: %.17g\n", p.key, v);
      return parseConfig(kAnchors + context + text, "cfg.yaml", "/base");
    };
    const double lo = (key == "score_saturation") ? std::nextafter(p.min, p.max) : p.min;
    const double hi = (key == "score_nominal") ? std::nextafter(p.max, p.min) : p.max;
    EXPECT_DOUBLE_EQ(p.get(parse(lo).params), lo);
    EXPECT_DOUBLE_EQ(p.get(parse(hi).params), hi);
    for (double outside : {p.min - std::max(1.0, std::abs(p.min)), p.max + std::max(1.0, std::abs(p.max))})
    {
      try
      {
        parse(outside);
        ADD_FAILURE() << "accepted " << outside;
      }
      catch (const ConfigError& e)
      {
        EXPECT_NE(std::string(e.what()).find(key + ": must be in ["), std::string::npos) << e.what();
      }
    }
  }
  EXPECT_EQ(findScalarParameter("no_such_key"), nullptr);
  ASSERT_NE(findScalarParameter("accel_noise_density"), nullptr);
  EXPECT_DOUBLE_EQ(findScalarParameter("accel_noise_density")->max, 1e6);
}

TEST(ConfigFile, EveryKeyIsReadAndAbsoluteModelPathsAreKept)
{
  const Config c = parseConfig(kAnchors +
                                   "model: /models/x.onnx\nmode: static\nscore_nominal: 0.02\nscore_saturation: 0.2\n"
                                   "variance_min: 0.002\nvariance_max: 0.2\nbias_slope: 1.0\nbias_offset: 0.05\n"
                                   "bias_max: 0.4\nstatic_variance: 0.02\naccel_noise_density: 2\ngate_threshold: 16\n"
                                   "max_range: 30\ntime_jump_reset: 2\ninit_window: 0.5\ninit_velocity_stddev: 0.3\n"
                                   "divergence_variance: 50\nodom_frame: wheel_odom\ntag_height: 0.25\n"
                                   "tag_offset: [0.3, 0.1, 0.2]\ninput_type: range\nodom_max_age: 0.5\nopencv_threads: 1\n"
                                   "require_model: true\npublish_tf: false\nanchors_from_tf: true\nanchor_timeout: 3\n"
                                   "input_timeout: 0.5\ninput_error_timeout: 4\ntrail_length: 10\n",
                               "cfg.yaml", "/base");
  EXPECT_EQ(c.model, "/models/x.onnx");
  EXPECT_EQ(c.params.mode, FilterMode::kStatic);
  EXPECT_DOUBLE_EQ(c.params.mapping.score_nominal, 0.02);
  EXPECT_DOUBLE_EQ(c.params.mapping.score_saturation, 0.2);
  EXPECT_DOUBLE_EQ(c.params.mapping.variance_min, 0.002);
  EXPECT_DOUBLE_EQ(c.params.mapping.variance_max, 0.2);
  EXPECT_DOUBLE_EQ(c.params.mapping.bias_slope, 1.0);
  EXPECT_DOUBLE_EQ(c.params.mapping.bias_offset, 0.05);
  EXPECT_DOUBLE_EQ(c.params.mapping.bias_max, 0.4);
  EXPECT_DOUBLE_EQ(c.params.static_variance, 0.02);
  EXPECT_DOUBLE_EQ(c.params.ekf.accel_noise_density, 2.0);
  EXPECT_DOUBLE_EQ(c.params.ekf.gate_threshold, 16.0);
  EXPECT_DOUBLE_EQ(c.params.max_range, 30.0);
  EXPECT_DOUBLE_EQ(c.params.time_jump_reset, 2.0);
  EXPECT_DOUBLE_EQ(c.params.init_window, 0.5);
  EXPECT_DOUBLE_EQ(c.params.init_velocity_stddev, 0.3);
  EXPECT_DOUBLE_EQ(c.params.divergence_variance, 50.0);
  EXPECT_EQ(c.odom_frame, "wheel_odom");
  EXPECT_DOUBLE_EQ(c.params.ekf.tag_height, 0.25);
  EXPECT_EQ(c.base.tag_offset, Eigen::Vector2d(0.3, 0.1));
  EXPECT_EQ(c.node.input_type, "range");
  EXPECT_DOUBLE_EQ(c.node.odom_max_age, 0.5);
  EXPECT_EQ(c.node.opencv_threads, 1);
  EXPECT_TRUE(c.node.require_model);
  EXPECT_FALSE(c.node.publish_tf);
  EXPECT_TRUE(c.node.anchors_from_tf);
  EXPECT_DOUBLE_EQ(c.node.anchor_timeout, 3.0);
  EXPECT_DOUBLE_EQ(c.node.input_timeout, 0.5);
  EXPECT_DOUBLE_EQ(c.node.input_error_timeout, 4.0);
  EXPECT_EQ(c.node.trail_length, 10);
}

TEST(ConfigFile, RelativeModelPathsResolveAgainstTheFilesFolder)
{
  EXPECT_EQ(parseConfig(kAnchors + "model: m/lab.onnx\n", "cfg.yaml", "/base").model, "/base/m/lab.onnx");
}

TEST(ConfigFile, ErrorsNameTheFileAndTheKey)
{
  EXPECT_NE(errorOf(kAnchors + "modle: static\n").find("cfg.yaml: unknown key 'modle'"), std::string::npos);
  EXPECT_NE(errorOf(kAnchors + "mode: fancy\n").find("mode: 'fancy'"), std::string::npos);
  EXPECT_NE(errorOf(kAnchors + "static_variance: -1\n").find("static_variance"), std::string::npos);
  EXPECT_NE(errorOf(kAnchors + "static_variance: high\n").find("static_variance: expected a number"),
            std::string::npos);
  EXPECT_NE(errorOf(kAnchors + "world_frame: [a]\n").find("world_frame: expected a string"), std::string::npos);
  EXPECT_NE(errorOf(kAnchors + "require_model: maybe\n").find("require_model: expected true or false"),
            std::string::npos);
  EXPECT_NE(errorOf(kAnchors + "input_timeout: 5\ninput_error_timeout: 2\n").find("input_error_timeout"),
            std::string::npos);
  EXPECT_NE(errorOf(kAnchors + "trail_length: 2.5\n").find("trail_length: expected an integer"), std::string::npos);
  EXPECT_NE(errorOf(kAnchors + "score_saturation: 0.01\n").find("score_saturation"), std::string::npos);
  EXPECT_NE(errorOf("mode: static\n").find("anchors: missing"), std::string::npos);
  EXPECT_NE(errorOf("anchors: 3\n").find("anchors: expected a list"), std::string::npos);
  EXPECT_NE(errorOf("anchors:\n  - {id: A0, position: [0, 0]}\n").find("anchors[0].position: expected [x, y, z]"),
            std::string::npos);
  EXPECT_NE(errorOf("anchors:\n  - {id: A0, pos: [0, 0, 1]}\n").find("anchors[0]: unknown key 'pos'"),
            std::string::npos);
  EXPECT_NE(errorOf(kAnchors + "  - {id: \"A1\", position: [1.0, 1.0, 1.0]}\n").find("duplicate id 'A1'"),
            std::string::npos);
  EXPECT_NE(errorOf("anchors: [unclosed\n").find("cfg.yaml"), std::string::npos);
}

TEST(ConfigFile, MissingFileIsNamed)
{
  try
  {
    loadConfigFile("/nonexistent/cfg.yaml");
    FAIL();
  }
  catch (const ConfigError& e)
  {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/cfg.yaml"), std::string::npos);
  }
}

TEST(ConfigFile, AMissingModelIsAModelErrorNamingTheFile)
{
  Config c = parseConfig(kAnchors + "model: missing.onnx\n", "cfg.yaml", "/base");
  try
  {
    loadConfiguredModel(c);
    FAIL();
  }
  catch (const ModelError& e)
  {
    EXPECT_NE(std::string(e.what()).find("/base/missing.onnx"), std::string::npos);
  }
}

// PyYAML's and rosparam's default style puts block sequences at their key's indentation.
TEST(ConfigFile, AcceptsUnindentedBlockSequences)
{
  const std::string yaml =
      "# written by yaml.safe_dump\n"
      "anchors:\n"
      "- id: A0\n"
      "  position:\n"
      "  - 0.0\n"
      "  - 0.0\n"
      "  - 1.5\n"
      "- id: A1   # second\n"
      "  position: [6.0, 0.0, 1.5]\n"
      "- {id: A2, position: [6.0, 3.0, 1.5]}\n"
      "\n"
      "mode: static\n"
      "tag_height: 0.25\n";
  const Config c = parseConfig(yaml, "cfg.yaml", "/base");
  ASSERT_EQ(c.anchors.size(), 3u);
  EXPECT_EQ(c.anchors[1].id, "A1");
  EXPECT_DOUBLE_EQ(c.anchors[0].position.z(), 1.5);
  EXPECT_DOUBLE_EQ(c.anchors[2].position.y(), 3.0);
  EXPECT_EQ(c.params.mode, FilterMode::kStatic);
  EXPECT_DOUBLE_EQ(c.params.ekf.tag_height, 0.25);
}

// What `rosparam dump` writes for a nodelet's namespace: plain YAML, booleans as YAML
// booleans, every float with a decimal point, large and small numbers in e-notation, and
// dynamic_reconfigure's own copies of its parameters.
TEST(ConfigFile, ReadsARosparamDump)
{
  const std::string dump =
      "accel_noise_density: 0.5\n"
      "anchors:\n"
      "- id: A0\n"
      "  position: [0.0, 0.0, 1.5]\n"
      "- id: '101'\n"
      "  position: [6.0, 0.0, 1.5]\n"
      "- id: 102\n"
      "  position: [6.0, 3.0, 1.5]\n"
      "divergence_variance: 1000000000000\n"
      "gate_threshold: 9.0\n"
      "mode: static\n"
      "publish_tf: false\n"
      "require_model: True\n"
      "static_variance: 1.0e-05\n"
      "trail_length: 10\n";
  const Config c = parseConfig(dump, "dump.yaml", "/base");
  EXPECT_EQ(c.anchors[1].id, "101");
  EXPECT_EQ(c.anchors[2].id, "102");
  EXPECT_DOUBLE_EQ(c.params.divergence_variance, 1e12);  // not wrapped to 32 bits
  EXPECT_DOUBLE_EQ(c.params.static_variance, 1e-5);
  EXPECT_FALSE(c.node.publish_tf);
  EXPECT_TRUE(c.node.require_model);
  EXPECT_EQ(c.node.trail_length, 10);
  // Errors still name the file and the key.
  for (const auto& [text, expected] : std::vector<std::pair<std::string, std::string>>{
           {"publish_tf: maybe\n", "dump.yaml: publish_tf: expected true or false"},
           {"gate_threshold: [1, 2]\n", "dump.yaml: gate_threshold: expected a number"},
           {"trail_length: 2.5\n", "dump.yaml: trail_length: expected an integer"},
           {"anchors: {id: A0}\n", "dump.yaml: anchors: expected a list"},
           {"gate_threshold: 9\n  bad indent: [\n", "dump.yaml: not valid YAML (line"}})
  {
    try
    {
      parseConfig(text + "mode: static\n", "dump.yaml", "/base");
      ADD_FAILURE() << "accepted " << text;
    }
    catch (const ConfigError& e)
    {
      EXPECT_EQ(std::string(e.what()).rfind(expected, 0), 0u) << e.what();
    }
  }
}

// The shipped configurations (models/, made by scripts/make_default_models) load with
// their models in the core library, and their anchors are those of the simulated lab.
TEST(ShippedModels, EveryConfigurationLoadsWithItsModel)
{
  for (int n : {6, 5, 4})
  {
    const std::string path = std::string(UWB_MODELS_DIR) + "/lab_" + std::to_string(n) + "_anchors_config.yaml";
    const Config c = loadConfigFile(path);
    EXPECT_EQ(c.anchors.size(), static_cast<std::size_t>(n)) << path;
    EXPECT_EQ(c.params.mode, FilterMode::kNoveltyFull);
    NoveltyPipeline p = makePipeline(c);
    EXPECT_TRUE(p.hasModel());
  }
}

TEST(ConfigFile, OverridesUseTheSameSchemaAndValidation)
{
  Config c = parseConfig(kAnchors, "cfg.yaml", "/base");
  applyConfigOverride(c, "gate_threshold", "9");
  applyConfigOverride(c, "mode", "static");
  EXPECT_DOUBLE_EQ(c.params.ekf.gate_threshold, 9.0);
  EXPECT_EQ(c.params.mode, FilterMode::kStatic);
  EXPECT_THROW(applyConfigOverride(c, "gate_threshold", "-1"), ConfigError);
  EXPECT_DOUBLE_EQ(c.params.ekf.gate_threshold, 9.0);  // unchanged on error
  EXPECT_THROW(applyConfigOverride(c, "no_such_key", "1"), ConfigError);
}

namespace
{
AutoencoderMetadata calibratedMetadata()
{
  AutoencoderMetadata m;
  m.format_version = 2;
  m.anchor_ids = {"A0", "A1", "A2"};
  m.calibration = ModelCalibration{"ground_truth", {{"variance_min", 0.004}, {"score_nominal", 0.03}}, {0.1, 0.2, 0.3}};
  return m;
}

std::string writeTemp(const std::string& name, const std::string& text)
{
  const std::string path = ::testing::TempDir() + name;
  std::FILE* f = std::fopen(path.c_str(), "w");
  std::fputs(text.c_str(), f);
  std::fclose(f);
  return path;
}
}  // namespace

TEST(ConfigFile, MotionModelIsConstantVelocityByDefaultOrOdometry)
{
  EXPECT_EQ(parseConfig(kAnchors, "cfg.yaml", "/base").params.motion_model, MotionModel::kConstantVelocity);
  EXPECT_EQ(parseConfig(kAnchors + "motion_model: odometry\n", "cfg.yaml", "/base").params.motion_model,
            MotionModel::kOdometry);
  Config c = parseConfig(kAnchors, "cfg.yaml", "/base");
  applyConfigOverride(c, "motion_model", "odometry");  // replay_bag --set motion_model=odometry
  EXPECT_EQ(c.params.motion_model, MotionModel::kOdometry);
  const std::string e = errorOf(kAnchors + "motion_model: wheels\n");
  EXPECT_NE(e.find("motion_model: 'wheels' is not one of constant_velocity, odometry"), std::string::npos) << e;
  const std::string n = errorOf(kAnchors + "odometry_noise_along: -1\n");
  EXPECT_NE(n.find("odometry_noise_along"), std::string::npos) << n;
}

TEST(ConfigFile, PaperDefaultsRestoreThePapersConstantsForKeysNotSet)
{
  const Config robust = parseConfig(kAnchors, "cfg.yaml", "/base");
  EXPECT_GT(robust.params.ekf.robust_threshold, 0.0);
  EXPECT_GT(robust.params.ekf.gate_threshold, 0.0);
  EXPECT_GT(robust.params.recovery_timeout, 0.0);
  EXPECT_GT(robust.params.mapping.score_smoothing, 0.0);
  const Config paper = parseConfig(kAnchors + "paper_defaults: true\ngate_threshold: 9\n", "cfg.yaml", "/base");
  EXPECT_TRUE(paper.paper_defaults);
  EXPECT_EQ(paper.params.ekf.robust_threshold, 0.0);
  EXPECT_EQ(paper.params.recovery_timeout, 0.0);
  EXPECT_EQ(paper.params.mapping.score_smoothing, 0.0);
  EXPECT_DOUBLE_EQ(paper.params.mapping.bias_slope, 0.885);
  EXPECT_DOUBLE_EQ(paper.params.static_variance, 0.01);
  EXPECT_EQ(paper.params.ekf.gate_threshold, 9.0);  // set by the file: kept
  // The same as an override (replay_bag --set paper_defaults=true).
  Config c = parseConfig(kAnchors + "gate_threshold: 4\n", "cfg.yaml", "/base");
  applyConfigOverride(c, "paper_defaults", "true");
  EXPECT_EQ(c.params.ekf.robust_threshold, 0.0);
  EXPECT_EQ(c.params.ekf.gate_threshold, 4.0);
}

TEST(ConfigFile, TheModelsCalibrationFillsOnlyKeysTheConfigurationDoesNotSet)
{
  Config c = parseConfig(kAnchors + "score_nominal: 0.05\n", "cfg.yaml", "/base");
  const std::vector<std::string> applied = applyModelCalibration(c, calibratedMetadata());
  EXPECT_EQ(applied, (std::vector<std::string>{"variance_min", "anchor_bias"}));
  EXPECT_DOUBLE_EQ(c.params.mapping.variance_min, 0.004);
  EXPECT_DOUBLE_EQ(c.params.mapping.score_nominal, 0.05);  // the configuration's own value wins
  EXPECT_EQ(c.params.anchor_bias, (std::vector<double>{0.1, 0.2, 0.3}));
  // ... and an explicit anchor_bias (or an override) wins too.
  Config d = parseConfig(kAnchors + "anchor_bias: [0, 0, 0.5]\n", "cfg.yaml", "/base");
  applyModelCalibration(d, calibratedMetadata());
  EXPECT_EQ(d.params.anchor_bias, (std::vector<double>{0.0, 0.0, 0.5}));
  // paper_defaults ignores the calibration; a format 1 sidecar has none.
  Config p = parseConfig(kAnchors + "paper_defaults: true\n", "cfg.yaml", "/base");
  EXPECT_TRUE(applyModelCalibration(p, calibratedMetadata()).empty());
  EXPECT_DOUBLE_EQ(p.params.mapping.variance_min, 0.001);
  AutoencoderMetadata old = calibratedMetadata();
  old.calibration.reset();
  Config q = parseConfig(kAnchors, "cfg.yaml", "/base");
  EXPECT_TRUE(applyModelCalibration(q, old).empty());
  EXPECT_DOUBLE_EQ(q.params.mapping.variance_min, 0.001);
}

TEST(ConfigFile, AnInvalidCalibrationIsRefusedNamingIt)
{
  AutoencoderMetadata m = calibratedMetadata();
  m.calibration->values = {{"variance_min", 0.5}};  // above variance_max 0.1
  Config c = parseConfig(kAnchors, "cfg.yaml", "/base");
  try
  {
    applyModelCalibration(c, m);
    FAIL() << "no error";
  }
  catch (const ConfigError& e)
  {
    EXPECT_NE(std::string(e.what()).find("calibration"), std::string::npos) << e.what();
  }
  EXPECT_DOUBLE_EQ(c.params.mapping.variance_min, 0.001);  // unchanged
}

TEST(ConfigFile, SidecarFormat2CarriesTheCalibrationAndFormat1StillLoads)
{
  const std::string base = "%YAML 1.0\n---\nanchor_ids: [A0, A1, A2]\nnormalization:\n"
                           "  range_min: [0, 0, 0]\n  range_max: [8, 8, 8]\n";
  const AutoencoderMetadata v1 = Autoencoder::readMetadata(writeTemp("v1.yaml", base + "format_version: 1\n"));
  EXPECT_EQ(v1.format_version, 1);
  EXPECT_FALSE(v1.calibration.has_value());
  const AutoencoderMetadata v2 = Autoencoder::readMetadata(writeTemp(
      "v2.yaml", base + "format_version: 2\ncalibration:\n  source: innovations\n  variance_min: 0.004\n"
                        "  anchor_bias: [0.1, 0.2, 0.3]\n  report: {note: free text}\n"));
  EXPECT_EQ(v2.format_version, 2);
  ASSERT_TRUE(v2.calibration.has_value());
  EXPECT_EQ(v2.calibration->source, "innovations");
  ASSERT_EQ(v2.calibration->values.size(), 1u);
  EXPECT_EQ(v2.calibration->values[0].first, "variance_min");
  EXPECT_EQ(v2.calibration->anchor_bias, (std::vector<double>{0.1, 0.2, 0.3}));
  for (const std::string& bad : {"calibration:\n  colour: 3\n", "calibration:\n  anchor_bias: [0.1]\n",
                                 "calibration:\n  variance_min: [1, 2]\n"})
  {
    try
    {
      Autoencoder::readMetadata(writeTemp("bad.yaml", base + bad));
      FAIL() << "accepted: " << bad;
    }
    catch (const ModelError& e)
    {
      EXPECT_NE(std::string(e.what()).find("bad.yaml: calibration"), std::string::npos) << e.what();
    }
  }
}

// The range error model's scale: from the file, an override or the sidecar (which a key
// the configuration sets wins over), bounded, and dropped by paper_defaults.
TEST(ConfigFile, AnchorScaleComesFromTheFileOrTheSidecarAndIsBounded)
{
  const Config file = parseConfig(kAnchors + "anchor_scale: [0.05, -0.02, 0]\n", "cfg.yaml", "/base");
  EXPECT_EQ(file.params.anchor_scale, (std::vector<double>{0.05, -0.02, 0.0}));
  EXPECT_THROW(parseConfig(kAnchors + "anchor_scale: [0.2, 0, 0]\n", "cfg.yaml", "/base"), ConfigError);
  // (one value per anchor: checked where the anchors are known, AnchorScaleNeedsOneBoundedValuePerAnchor)
  Config o = parseConfig(kAnchors, "cfg.yaml", "/base");
  applyConfigOverride(o, "anchor_scale", "[0.01, 0.02, 0.03]");
  EXPECT_EQ(o.params.anchor_scale, (std::vector<double>{0.01, 0.02, 0.03}));

  const std::string base = "%YAML 1.0\n---\nanchor_ids: [A0, A1, A2]\nnormalization:\n"
                           "  range_min: [0, 0, 0]\n  range_max: [8, 8, 8]\nformat_version: 2\n";
  const AutoencoderMetadata m = Autoencoder::readMetadata(writeTemp(
      "scale.yaml", base + "calibration:\n  anchor_bias: [0.1, 0.2, 0.3]\n  anchor_scale: [0.04, 0.05, 0.06]\n"));
  ASSERT_TRUE(m.calibration.has_value());
  EXPECT_EQ(m.calibration->anchor_scale, (std::vector<double>{0.04, 0.05, 0.06}));
  Config c = parseConfig(kAnchors, "cfg.yaml", "/base");
  const std::vector<std::string> applied = applyModelCalibration(c, m);
  EXPECT_NE(std::find(applied.begin(), applied.end(), "anchor_scale"), applied.end());
  EXPECT_EQ(c.params.anchor_scale, (std::vector<double>{0.04, 0.05, 0.06}));
  Config own = parseConfig(kAnchors + "anchor_scale: [0, 0, 0]\n", "cfg.yaml", "/base");
  applyModelCalibration(own, m);
  EXPECT_EQ(own.params.anchor_scale, (std::vector<double>{0.0, 0.0, 0.0}));
  Config paper = parseConfig(kAnchors + "paper_defaults: true\n", "cfg.yaml", "/base");
  EXPECT_TRUE(applyModelCalibration(paper, m).empty());
  EXPECT_TRUE(paper.params.anchor_scale.empty());
  // A sidecar scale out of bounds is refused naming the calibration.
  const AutoencoderMetadata bad = Autoencoder::readMetadata(
      writeTemp("scale_bad.yaml", base + "calibration:\n  anchor_scale: [0.3, 0, 0]\n"));
  Config d = parseConfig(kAnchors, "cfg.yaml", "/base");
  try
  {
    applyModelCalibration(d, bad);
    FAIL() << "no error";
  }
  catch (const ConfigError& e)
  {
    EXPECT_NE(std::string(e.what()).find("anchor_scale"), std::string::npos) << e.what();
  }
  EXPECT_THROW(Autoencoder::readMetadata(writeTemp("scale_n.yaml", base + "calibration:\n  anchor_scale: [0.1]\n")),
               ModelError);
}

// The range error model's undetermined combinations (range_model_uncertainty): groups of
// two values per anchor, from the file or the sidecar like the other lists, refused with
// the key's name when the groups are not whole, dropped by paper_defaults.
TEST(ConfigFile, RangeModelUncertaintyComesInWholeGroupsFromTheFileOrTheSidecar)
{
  const Config file =
      parseConfig(kAnchors + "range_model_uncertainty: [0.8, 0.8, 0.8, 0, 0, 0]\n", "cfg.yaml", "/base");
  EXPECT_EQ(file.params.range_model_uncertainty, (std::vector<double>{0.8, 0.8, 0.8, 0.0, 0.0, 0.0}));
  EXPECT_NO_THROW(file.params.validateFor(3));
  PipelineParams half = file.params;
  half.range_model_uncertainty.pop_back();
  try
  {
    half.validateFor(3);
    FAIL() << "accepted 5 values for 3 anchors";
  }
  catch (const ConfigError& e)
  {
    EXPECT_NE(std::string(e.what()).find("range_model_uncertainty"), std::string::npos) << e.what();
  }
  const std::string base = "%YAML 1.0\n---\nanchor_ids: [A0, A1, A2]\nnormalization:\n"
                           "  range_min: [0, 0, 0]\n  range_max: [8, 8, 8]\nformat_version: 2\n";
  const AutoencoderMetadata m = Autoencoder::readMetadata(writeTemp(
      "held.yaml", base + "calibration:\n  range_model_uncertainty: [0.5, 0.5, 0.5, 0, 0, 0, 0, 0.1, -0.1, 0, 0, 0]\n"));
  ASSERT_TRUE(m.calibration.has_value());
  ASSERT_EQ(m.calibration->range_model_uncertainty.size(), 12u);  // two combinations
  Config c = parseConfig(kAnchors, "cfg.yaml", "/base");
  const std::vector<std::string> applied = applyModelCalibration(c, m);
  EXPECT_NE(std::find(applied.begin(), applied.end(), "range_model_uncertainty"), applied.end());
  EXPECT_EQ(c.params.range_model_uncertainty, m.calibration->range_model_uncertainty);
  Config paper = parseConfig(kAnchors + "paper_defaults: true\n", "cfg.yaml", "/base");
  EXPECT_TRUE(applyModelCalibration(paper, m).empty());
  EXPECT_TRUE(paper.params.range_model_uncertainty.empty());
  Config own = parseConfig(kAnchors, "cfg.yaml", "/base");
  applyConfigOverride(own, "range_model_uncertainty", "[]");  // e.g. the oracle baseline: none
  applyModelCalibration(own, m);
  EXPECT_TRUE(own.params.range_model_uncertainty.empty());
  EXPECT_THROW(Autoencoder::readMetadata(
                   writeTemp("held_n.yaml", base + "calibration:\n  range_model_uncertainty: [0.5, 0.5, 0.5]\n")),
               ModelError);
}

// assemblePipeline: the one way the drivers build a pipeline, and its model-error policy.
TEST(AssemblePipeline, AMissingNetworkRefusesOrRunsStaticWithTheSidecarsCalibration)
{
  const std::string sidecar = "anchor_ids: [A0, A1, A2]\nnormalization: {range_min: 0, range_max: 8}\n"
                              "format_version: 2\ncalibration: {source: test, variance_min: 0.004}\n";
  writeTemp("assembled.yaml", sidecar);
  Config c = parseConfig(kAnchors + "mode: static\nmodel: " + ::testing::TempDir() + "assembled.onnx\n", "cfg.yaml",
                         "/base");
  // No network file: kRefuse throws, naming it; kRunStatic runs static with the sidecar's calibration.
  try
  {
    assemblePipeline(c, ModelErrorPolicy::kRefuse);
    FAIL() << "no error";
  }
  catch (const ModelError& e)
  {
    EXPECT_NE(std::string(e.what()).find("assembled.onnx"), std::string::npos) << e.what();
  }
  const AssembledPipeline degraded = assemblePipeline(c, ModelErrorPolicy::kRunStatic);
  EXPECT_FALSE(degraded.pipeline.hasModel());
  EXPECT_EQ(degraded.pipeline.params().mode, FilterMode::kStatic);
  EXPECT_NE(degraded.model_error.find("assembled.onnx"), std::string::npos) << degraded.model_error;
  EXPECT_EQ(degraded.calibrated, (std::vector<std::string>{"variance_min"}));
  EXPECT_DOUBLE_EQ(degraded.pipeline.params().mapping.variance_min, 0.004);
  EXPECT_DOUBLE_EQ(degraded.config.params.mapping.variance_min, 0.004);
}

TEST(AssemblePipeline, ANoveltyModeWithoutAModelRefusesOrRunsStatic)
{
  const Config c = parseConfig(kAnchors + "mode: novelty_full\n", "cfg.yaml", "/base");
  EXPECT_THROW(assemblePipeline(c, ModelErrorPolicy::kRefuse), ModelError);
  const AssembledPipeline a = assemblePipeline(c, ModelErrorPolicy::kRunStatic);
  EXPECT_EQ(a.pipeline.params().mode, FilterMode::kStatic);
  EXPECT_EQ(a.config.params.mode, FilterMode::kStatic);
  EXPECT_NE(a.model_error.find("needs a model"), std::string::npos) << a.model_error;
  EXPECT_TRUE(a.calibrated.empty());
}

TEST(AssemblePipeline, AModelForOtherAnchorsGivesNoCalibration)
{
  // The test model is for six anchors A0..A5; this configuration has three.
  Config c = parseConfig(kAnchors + "mode: novelty_full\nmodel: " + test::dataPath("test_autoencoder.onnx") + "\n",
                         "cfg.yaml", "/base");
  EXPECT_THROW(assemblePipeline(c, ModelErrorPolicy::kRefuse), ModelError);
  const AssembledPipeline a = assemblePipeline(c, ModelErrorPolicy::kRunStatic);
  EXPECT_EQ(a.pipeline.params().mode, FilterMode::kStatic);
  EXPECT_TRUE(a.calibrated.empty());
  EXPECT_NE(a.model_error.find("A3"), std::string::npos) << a.model_error;
}

// A live model swap (the nodelet's ~reload_model): the new sidecar's calibration replaces
// the old one's for every key the user's file does not set, a reconfigured key stays, the
// filter keeps its state, the new network scores from the next message, and a model for
// other anchors (or no file) changes nothing.
TEST(ModelSwap, TheNewModelAndItsCalibrationFromTheNextMessageWithTheFilterKept)
{
  const std::string onnx = test::dataPath("test_autoencoder.onnx");
  const std::string wider = ::testing::TempDir() + "wider.onnx";  // the test network, another sidecar
  std::filesystem::copy_file(onnx, wider, std::filesystem::copy_options::overwrite_existing);
  writeTemp("wider.yaml", "%YAML 1.0\n---\nformat_version: 2\nanchor_ids: [A0, A1, A2, A3, A4, A5]\n"
                          "normalization:\n  range_min: [-1, -1, -1, -1, -1, -1]\n  range_max: [10, 10, 10, 10, 10, 10]\n"
                          "calibration:\n  variance_min: 0.004\n  anchor_bias: [0.01, 0.02, 0.03, 0.04, 0.05, 0.06]\n");
  // test_config.yaml's site and network, with the robust defaults (no paper_defaults).
  const Config user = parseConfig(
      "anchors:\n  - {id: A0, position: [0.0, 0.0, 1.5]}\n  - {id: A1, position: [3.0, -1.0, 2.0]}\n"
      "  - {id: A2, position: [6.0, 0.0, 1.6]}\n  - {id: A3, position: [6.0, 3.0, 1.5]}\n"
      "  - {id: A4, position: [3.0, 4.0, 2.1]}\n  - {id: A5, position: [0.0, 3.0, 1.7]}\n"
      "tag_height: 0.3\nmode: novelty_full\nscore_nominal: 0.05\nmodel: " + onnx + "\n",
      "cfg.yaml", "/");
  NoveltyPipeline pipeline = makePipeline(user);
  std::mt19937 rng{3};
  double t = 0.0;
  for (; t < 3.0; t += 0.1)
    pipeline.process(t, test::rangesAt(user, test::figureEight(t), rng, 0.02, 0.1));
  PipelineParams reconfigured = pipeline.params();
  reconfigured.ekf.gate_threshold = 7.5;
  pipeline.setParams(reconfigured);
  const Eigen::Vector4d state = pipeline.state();
  const Eigen::Matrix4d covariance = pipeline.covariance();

  ModelSwap swap = prepareModelSwap(user, pipeline.params(), wider);
  EXPECT_EQ(swap.calibrated, (std::vector<std::string>{"variance_min", "anchor_bias"}));
  EXPECT_DOUBLE_EQ(swap.params.mapping.variance_min, 0.004);
  EXPECT_DOUBLE_EQ(swap.params.mapping.score_nominal, 0.05);  // the user's file's own value
  EXPECT_DOUBLE_EQ(swap.params.ekf.gate_threshold, 7.5);      // reconfigured, not calibrated: kept
  pipeline.replaceModel(std::move(swap.model), swap.params);
  EXPECT_EQ(pipeline.state(), state);
  EXPECT_EQ(pipeline.covariance(), covariance);
  EXPECT_DOUBLE_EQ(pipeline.params().mapping.variance_min, 0.004);

  auto scoresOf = [](const std::string& path, const std::vector<RangeInput>& ranges) {
    Autoencoder model = Autoencoder::load(path);
    std::vector<double> in, reconstructed(ranges.size()), scores(ranges.size());
    for (const RangeInput& r : ranges)
      in.push_back(r.range);
    model.run(in.data(), reconstructed.data(), scores.data());
    return reconstructed;
  };
  auto ranges = test::rangesAt(user, test::figureEight(t), rng, 0.02, 0.1);
  const std::vector<double> expected = scoresOf(wider, ranges), old = scoresOf(onnx, ranges);
  const PipelineOutput& out = pipeline.process(t, ranges);
  double differs = 0.0;
  for (std::size_t i = 0; i < ranges.size(); ++i)
  {
    EXPECT_NEAR(out.ranges[i].reconstructed, expected[i], 1e-9);
    differs = std::max(differs, std::abs(expected[i] - old[i]));
  }
  EXPECT_GT(differs, 1e-3) << "the two models must reconstruct differently for the check to mean anything";
  EXPECT_LT((pipeline.state().head<2>() - test::figureEight(t)).norm(), 0.1);

  // Re-surveyed anchors come with a swap (the same ids); other ids are refused, nothing changed.
  std::vector<Anchor> moved = user.anchors;
  moved[3].position.x() += 0.5;
  pipeline.replaceModel(Autoencoder::load(wider), pipeline.params(), AnchorSet(moved));
  EXPECT_DOUBLE_EQ(pipeline.anchors()[3].position.x(), user.anchors[3].position.x() + 0.5);
  std::vector<Anchor> renamed = moved;
  renamed[3].id = "A9";
  EXPECT_THROW(pipeline.replaceModel(Autoencoder::load(wider), pipeline.params(), AnchorSet(renamed)), ConfigError);
  EXPECT_EQ(pipeline.anchors()[3].id, "A3");

  // Back to the model without a calibration: nothing of the other's stays.
  const ModelSwap back = prepareModelSwap(user, pipeline.params(), onnx);
  EXPECT_TRUE(back.calibrated.empty());
  EXPECT_DOUBLE_EQ(back.params.mapping.variance_min, user.params.mapping.variance_min);
  EXPECT_EQ(back.params.anchor_bias, user.params.anchor_bias);
  // Other anchors, no file: refused, the running model kept.
  EXPECT_THROW(prepareModelSwap(user, pipeline.params(), std::string(UWB_MODELS_DIR) + "/lab_5_anchors.onnx"),
               ModelError);
  EXPECT_THROW(prepareModelSwap(user, pipeline.params(), "/nonexistent/model.onnx"), ModelError);
  EXPECT_THROW(pipeline.replaceModel(Autoencoder::load(std::string(UWB_MODELS_DIR) + "/lab_5_anchors.onnx"),
                                     pipeline.params()),
               ModelError);
  t += 0.1;
  ranges = test::rangesAt(user, test::figureEight(t), rng, 0.02, 0.1);
  const std::vector<double> still = scoresOf(wider, ranges);
  const PipelineOutput& next = pipeline.process(t, ranges);
  for (std::size_t i = 0; i < ranges.size(); ++i)
    EXPECT_NEAR(next.ranges[i].reconstructed, still[i], 1e-9);
}
