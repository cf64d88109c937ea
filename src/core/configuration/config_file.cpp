#include "uwb_novelty_ekf/configuration/config_file.h"

#include "uwb_novelty_ekf/errors.h"
#include "yaml_values.h"

#include <algorithm>
#include <cmath>
#include <functional>

namespace uwb_novelty_ekf
{
namespace
{
using Setter = std::function<void(Config&, const YAML::Node&, const std::string& where)>;

// The per-anchor lists of the range error model: a configuration key, and what a model's
// calibration may set (paper_defaults clears them; the configuration's own value wins).
struct CalibratedList
{
  const char* key;
  std::vector<double> PipelineParams::*param;
  std::vector<double> ModelCalibration::*calibrated;
};
constexpr CalibratedList kCalibratedLists[] = {
    {"anchor_bias", &PipelineParams::anchor_bias, &ModelCalibration::anchor_bias},
    {"anchor_scale", &PipelineParams::anchor_scale, &ModelCalibration::anchor_scale},
    {"range_model_uncertainty", &PipelineParams::range_model_uncertainty, &ModelCalibration::range_model_uncertainty},
};

double readNumber(const YAML::Node& n, const std::string& where)
{
  return detail::readScalar<double>(n, where, "a number");
}

std::string readString(const YAML::Node& n, const std::string& where)
{
  return detail::readScalar<std::string>(n, where, "a string");
}

Setter nodeFlag(bool NodeOptions::*field)
{
  return [field](Config& c, const YAML::Node& n, const std::string& w) {
    c.node.*field = detail::readScalar<bool>(n, w, "true or false");
  };
}

// A number of the heading fit (BaseFrameParams::validate() bounds it).
Setter baseNumber(double BaseFrameParams::*field)
{
  return [field](Config& c, const YAML::Node& n, const std::string& w) { c.base.*field = readNumber(n, w); };
}

Setter text(std::string Config::*field)
{
  return [field](Config& c, const YAML::Node& n, const std::string& w) { c.*field = readString(n, w); };
}

std::vector<Anchor> readAnchors(const YAML::Node& node, const std::string& where)
{
  if (!node.IsSequence())
    throw ConfigError(where + ": expected a list of {id: ..., position: [x, y, z]}");
  std::vector<Anchor> anchors;
  for (std::size_t i = 0; i < node.size(); ++i)
  {
    const YAML::Node item = node[i];
    const std::string at = where + "[" + std::to_string(i) + "]";
    if (!item.IsMap())
      throw ConfigError(at + ": expected {id: ..., position: [x, y, z]}");
    for (const auto& entry : item)
    {
      const std::string key = entry.first.as<std::string>();
      if (key != "id" && key != "position")
        throw ConfigError(at + ": unknown key '" + key + "' (known: id, position)");
    }
    Anchor a;
    a.id = readString(item["id"], at + ".id");  // an unquoted numeric id (101) is its text
    if (!item["position"])
      throw ConfigError(at + " (id '" + a.id + "'): missing position");
    const std::vector<double> p = detail::readNumbers(item["position"], at + ".position");
    if (p.size() != 3)
      throw ConfigError(at + ".position: expected [x, y, z], got " + std::to_string(p.size()) + " numbers");
    a.position = Eigen::Vector3d(p[0], p[1], p[2]);
    anchors.push_back(a);
  }
  return anchors;
}

// Every key but the pipeline's scalar parameters, which findSetter() adds from their table.
std::vector<std::pair<std::string, Setter>> schema()
{
  return {
      {"world_frame", text(&Config::world_frame)},
      {"base_frame", text(&Config::base_frame)},
      {"odom_frame", text(&Config::odom_frame)},
      {"anchors", [](Config& c, const YAML::Node& n, const std::string& w) { c.anchors = readAnchors(n, w); }},
      {"model", text(&Config::model)},
      {"mode", [](Config& c, const YAML::Node& n, const std::string& w) {
         c.params.mode = parseFilterMode(readString(n, w));
       }},
      {"tag_offset", [](Config& c, const YAML::Node& n, const std::string& w) {
         const std::vector<double> v = detail::readNumbers(n, w);
         if (v.size() != 2 && v.size() != 3)
           throw ConfigError(w + ": expected [x, y] or [x, y, z] (m, the tag in the base frame)");
         c.base.tag_offset = Eigen::Vector2d(v[0], v[1]);
       }},
      {"alignment_path_length", baseNumber(&BaseFrameParams::alignment_path_length)},
      {"alignment_min_spread", baseNumber(&BaseFrameParams::alignment_min_spread)},
      {"alignment_max_stddev", baseNumber(&BaseFrameParams::alignment_max_stddev)},
      {"motion_model", [](Config& c, const YAML::Node& n, const std::string& w) {
         const std::string v = readString(n, w);
         try
         {
           c.params.motion_model = parseMotionModel(v);
         }
         catch (const ConfigError&)
         {
           throw ConfigError(w + ": '" + v + "' is not one of constant_velocity, odometry");
         }
       }},
      {"paper_defaults", [](Config& c, const YAML::Node& n, const std::string& w) {
         c.paper_defaults = detail::readScalar<bool>(n, w, "true or false");
       }},
      {"require_model", nodeFlag(&NodeOptions::require_model)},
      {"publish_tf", nodeFlag(&NodeOptions::publish_tf)},
      {"anchors_from_tf", nodeFlag(&NodeOptions::anchors_from_tf)},
      {"input_type", [](Config& c, const YAML::Node& n, const std::string& w) { c.node.input_type = readString(n, w); }},
  };
}

// The entry of `key`: the schema's own, a scalar parameter of the pipeline, a list of the
// range error model, or a numeric option of the node.
const Setter* findSetter(const std::string& key)
{
  static const std::vector<std::pair<std::string, Setter>> table = [] {
    auto all = schema();
    for (const ScalarParameter& p : scalarParameters())
      all.emplace_back(p.key, [&p](Config& c, const YAML::Node& n, const std::string& w) {
        p.field(c.params) = readNumber(n, w);
      });
    for (const CalibratedList& list : kCalibratedLists)
      all.emplace_back(list.key, [&list](Config& c, const YAML::Node& n, const std::string& w) {
        c.params.*list.param = detail::readNumbers(n, w);
      });
    for (const NodeParameter& p : nodeParameters())
      all.emplace_back(p.key, [&p](Config& c, const YAML::Node& n, const std::string& w) {
        p.set(c.node, p.integer ? detail::readScalar<int>(n, w, "an integer") : readNumber(n, w));
      });
    return all;
  }();
  const auto it = std::find_if(table.begin(), table.end(), [&](const auto& e) { return e.first == key; });
  return it == table.end() ? nullptr : &it->second;
}

// Sets one key as the file would; `mark_explicit`: as if the file had it.
void setKey(Config& config, const std::string& key, const YAML::Node& value, bool mark_explicit)
{
  const Setter* setter = findSetter(key);
  if (!setter)
    throw ConfigError("unknown key '" + key + "' (see doc/configuration.md for the keys)");
  (*setter)(config, value, key);
  if (mark_explicit)
    config.explicit_keys.insert(key);
}

// The paper's constants (its lab) and behaviour (the table's `paper` column, and no
// per-anchor bias): what paper_defaults restores for every key the file does not set.
void applyPaperConstants(Config& config)
{
  for (const ScalarParameter& p : scalarParameters())
    if (p.isPaperConstant() && !config.explicit_keys.count(p.key))
      p.field(config.params) = p.paper;
  for (const CalibratedList& list : kCalibratedLists)
    if (!config.explicit_keys.count(list.key))
      (config.params.*list.param).clear();
}

bool isAbsolute(const std::string& path) { return !path.empty() && path.front() == '/'; }

std::vector<std::string> anchorIds(const Config& config)
{
  std::vector<std::string> ids;
  for (const Anchor& a : config.anchors)
    ids.push_back(a.id);
  return ids;
}

std::string dirName(const std::string& path)
{
  const std::size_t slash = path.find_last_of('/');
  return slash == std::string::npos ? "." : (slash == 0 ? "/" : path.substr(0, slash));
}
}  // namespace

#define UWB_NODE_OPTION(member, type)                                        \
  [](const NodeOptions& o) { return static_cast<double>(o.member); },       \
      [](NodeOptions& o, double v) { o.member = static_cast<type>(v); }

const std::vector<NodeParameter>& nodeParameters()
{
  static const std::vector<NodeParameter> table = {
      {"anchor_timeout", 1e-3, 1e6, false, "s", "without a valid range from an anchor: WARN",
       UWB_NODE_OPTION(anchor_timeout, double)},
      {"input_timeout", 1e-3, 1e6, false, "s", "without any range message: WARN", UWB_NODE_OPTION(input_timeout, double)},
      {"input_error_timeout", 1e-3, 1e6, false, "s", "without any range message: ERROR (at least input_timeout)",
       UWB_NODE_OPTION(input_error_timeout, double)},
      {"odom_max_age", 0.0, 1e3, false, "s",
       "when odom -> base is not yet known at the ranges' stamp, the latest is used if at most this much older",
       UWB_NODE_OPTION(odom_max_age, double)},
      {"trail_length", 0.0, 1e6, true, "", "estimates in the rviz trail", UWB_NODE_OPTION(trail_length, int)},
      {"opencv_threads", -1.0, 1024.0, true, "",
       "OpenCV's thread pool, process-wide: -1 leaves OpenCV alone, 1 is fastest for this network",
       UWB_NODE_OPTION(opencv_threads, int)},
      {"reorder_window", -1.0, 10.0, false, "s",
       "range messages put back in stamp order over this window; -1 = twice the input's median interval, 0 = off",
       UWB_NODE_OPTION(reorder_window, double)},
      {"max_stamp_ahead", 0.0, 1e6, false, "s",
       "a range message stamped more than this after ROS time (bag: record time) is refused",
       UWB_NODE_OPTION(max_stamp_ahead, double)},
  };
  return table;
}
#undef UWB_NODE_OPTION

void NodeOptions::validate() const
{
  for (const NodeParameter& p : nodeParameters())
    requireInRange(p.key, p.get(*this), p.min, p.max);
  if (input_error_timeout < input_timeout)
    throw ConfigError("input_error_timeout: must be >= input_timeout (" + std::to_string(input_timeout) + ")");
  if (input_type != "uwb_ranges" && input_type != "range")
    throw ConfigError("input_type: '" + input_type + "' is not one of uwb_ranges, range");
}

Config parseConfig(const std::string& yaml_text, const std::string& origin, const std::string& base_dir)
{
  return parseConfig(detail::parseYaml(yaml_text, origin), origin, base_dir);
}

Config parseConfig(const YAML::Node& root, const std::string& origin, const std::string& base_dir)
{
  if (root && !root.IsNull() && !root.IsMap())
    throw ConfigError(origin + ": the top level must be a mapping of keys to values");
  Config config;
  for (const auto& entry : root)
  {
    const std::string key = entry.first.as<std::string>();
    try
    {
      setKey(config, key, entry.second, true);
    }
    catch (const ConfigError& e)
    {
      throw ConfigError(origin + ": " + e.what());
    }
  }
  if (config.paper_defaults)
    applyPaperConstants(config);
  if (config.anchors.empty())
    throw ConfigError(origin + ": anchors: missing (a list of {id: ..., position: [x, y, z]})");
  if (!config.model.empty() && !isAbsolute(config.model))
    config.model = base_dir + "/" + config.model;
  try
  {
    AnchorSet validated(config.anchors);
    config.params.validate();
    config.base.validate();
    config.node.validate();
  }
  catch (const ConfigError& e)
  {
    throw ConfigError(origin + ": " + e.what());
  }
  return config;
}

void applyConfigOverride(Config& config, const std::string& key, const std::string& value)
{
  Config updated = config;
  setKey(updated, key, detail::parseYaml(value, "value of " + key), true);
  if (key == "paper_defaults" && updated.paper_defaults)
    applyPaperConstants(updated);
  AnchorSet validated(updated.anchors);
  updated.params.validate();
  updated.base.validate();
  updated.node.validate();
  config = updated;
}

Config loadConfigFile(const std::string& path)
{
  return parseConfig(detail::readTextFile(path), path, dirName(path));
}

std::optional<Autoencoder> loadConfiguredModel(const Config& config)
{
  if (config.model.empty())
    return std::nullopt;
  Autoencoder model = Autoencoder::load(config.model);
  model.checkAnchors(anchorIds(config));
  return model;
}

std::vector<std::string> applyModelCalibration(Config& config, const AutoencoderMetadata& model)
{
  std::vector<std::string> applied;
  if (config.paper_defaults || !model.calibration)
    return applied;
  Config updated = config;
  for (const auto& [key, value] : model.calibration->values)
    if (!updated.explicit_keys.count(key))
    {
      const ScalarParameter* p = findScalarParameter(key);
      if (!p)  // calibratedKeys() are all scalar parameters; a sidecar reader lets no other through
        throw ConfigError("the model's calibration: '" + key + "' is not a parameter");
      p->field(updated.params) = value;
      applied.push_back(key);
    }
  for (const CalibratedList& list : kCalibratedLists)
    if (!((*model.calibration).*list.calibrated).empty() && !updated.explicit_keys.count(list.key))
    {
      updated.params.*list.param = (*model.calibration).*list.calibrated;
      applied.push_back(list.key);
    }
  try
  {
    updated.params.validate();
  }
  catch (const ConfigError& e)
  {
    throw ConfigError(std::string("the model's calibration with this configuration: ") + e.what());
  }
  config = updated;
  return applied;
}

namespace
{
// kRunStatic without a usable network: the sidecar alone still carries the site's
// calibration, which the static filter must get as well (the baselines are compared
// calibrated); a sidecar that is missing too, or for other anchors, gives none.
std::vector<std::string> applySidecarCalibrationOnly(Config& config)
{
  try
  {
    const AutoencoderMetadata meta = Autoencoder::readMetadata(Autoencoder::defaultSidecarPath(config.model));
    if (meta.anchor_ids == anchorIds(config))
      return applyModelCalibration(config, meta);
  }
  catch (const ModelError&)
  {
  }
  return {};
}
}  // namespace

AssembledPipeline assemblePipeline(Config config, ModelErrorPolicy policy)
{
  std::optional<Autoencoder> model;
  std::vector<std::string> calibrated;
  std::string model_error;
  try
  {
    model = loadConfiguredModel(config);
    if (!model && config.params.mode != FilterMode::kStatic)
      throw ModelError(std::string("mode '") + toString(config.params.mode) + "' needs a model and 'model' is not set");
    if (model)
      calibrated = applyModelCalibration(config, model->metadata());
  }
  catch (const ModelError& e)
  {
    if (policy == ModelErrorPolicy::kRefuse)
      throw;
    model_error = e.what();
    model.reset();
    config.params.mode = FilterMode::kStatic;
    if (!config.model.empty())
      calibrated = applySidecarCalibrationOnly(config);
  }
  NoveltyPipeline pipeline(AnchorSet(config.anchors), config.params, std::move(model), config.base);
  return {std::move(pipeline), std::move(config), std::move(calibrated), std::move(model_error)};
}

ModelSwap prepareModelSwap(const Config& user_config, const PipelineParams& in_force, const std::string& model_path)
{
  Config with_model = user_config;
  with_model.model = model_path;
  std::optional<Autoencoder> model = loadConfiguredModel(with_model);
  if (!model)
    throw ModelError("no model given (an empty path)");
  std::vector<std::string> calibrated = applyModelCalibration(with_model, model->metadata());
  PipelineParams params = in_force;
  for (const std::string& key : calibratedKeys())
    if (!user_config.explicit_keys.count(key))
    {
      const ScalarParameter* p = findScalarParameter(key);
      p->field(params) = p->field(with_model.params);
    }
  for (const CalibratedList& list : kCalibratedLists)
    if (!user_config.explicit_keys.count(list.key))
      params.*list.param = with_model.params.*list.param;
  params.validate();
  return {std::move(*model), params, std::move(calibrated)};
}

NoveltyPipeline makePipeline(Config config)
{
  return std::move(assemblePipeline(std::move(config), ModelErrorPolicy::kRefuse).pipeline);
}
}  // namespace uwb_novelty_ekf
