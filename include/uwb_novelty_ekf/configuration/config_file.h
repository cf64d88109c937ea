// The configuration file (YAML) shared by the nodelet, the launch files and the tools.
// Schema: doc/interfaces.md; every key and its default: doc/configuration.md.
#pragma once

#include "uwb_novelty_ekf/geometry/anchors.h"
#include "uwb_novelty_ekf/novelty/autoencoder.h"
#include "uwb_novelty_ekf/geometry/base_frame.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"

#include <optional>
#include <set>
#include <string>
#include <vector>

namespace YAML
{
class Node;
}

namespace uwb_novelty_ekf
{
/// Options of the ROS drivers (nodelet, node). Plain values, parsed and validated here
/// with everything else so that one schema covers the whole file.
struct NodeOptions
{
  bool require_model = false;       ///< refuse to start without a usable model (else: static mode + ERROR)
  bool publish_tf = true;           ///< broadcast world -> odom (REP-105), or world -> base without odom_frame
  bool anchors_from_tf = false;     ///< read anchor positions from tf (world_frame -> anchor id frame)
  double anchor_timeout = 2.0;      ///< s without a range from an anchor: stale (WARN)
  double input_timeout = 1.0;       ///< s without any range message: WARN
  double input_error_timeout = 5.0; ///< s without any range message: ERROR
  int trail_length = 300;           ///< estimates kept in the rviz trail
  /// Which driver message the ranges arrive as: "uwb_ranges" (UwbRanges on uwb/ranges,
  /// one epoch per message) or "range" (sensor_msgs/Range on uwb/range, one range per
  /// message, anchor id = header.frame_id).
  std::string input_type = "uwb_ranges";
  /// s: when odom -> base is not yet known at the ranges' stamp, the latest one is used
  /// if it is at most this much older (the estimate is moved back to its stamp).
  double odom_max_age = 0.2;
  /// OpenCV's thread pool for the autoencoder's forward pass, which is process-wide (the
  /// whole nodelet manager): -1 leaves OpenCV alone (its default: all cores); 1 is
  /// fastest for one small network per message (no pool hand-over: 7.6 -> 2.0 us per
  /// forward pass on this machine) when nothing else in the process needs OpenCV's pool.
  int opencv_threads = -1;
  /// s: range messages are put back in stamp order over this window before they reach the
  /// filter (a message is processed once one this much newer has arrived; an older one than
  /// was already processed is counted and dropped). -1: derived from the input's own rate,
  /// twice the median interval between its stamps (ReorderBuffer); 0: arrival order.
  double reorder_window = -1.0;
  /// s: a range message stamped more than this after ROS time (replay_bag: after the bag's
  /// record time) has a bad clock: counted, refused, never on tf. A bound on the clocks of
  /// one robot's computers, which NTP or chrony keep within milliseconds.
  double max_stamp_ahead = 1.0;

  /// Throws ConfigError naming the first invalid option: a numeric one outside its bounds
  /// (nodeParameters()), input_error_timeout < input_timeout, an unknown input_type.
  void validate() const;
};

/// One numeric option of the nodelet and the node (NodeOptions): its key, valid closed
/// range, whether it is an integer, unit and one line of doc. The table serves the
/// configuration reader, NodeOptions::validate() and list_parameters --node (doc/configuration.md's
/// table of these options is its output).
struct NodeParameter
{
  const char* key;
  double min, max;
  bool integer;
  const char* unit;  ///< "" when dimensionless
  const char* doc;
  double (*get)(const NodeOptions&);
  void (*set)(NodeOptions&, double);
  double defaultValue() const { return get(NodeOptions{}); }
};
const std::vector<NodeParameter>& nodeParameters();

struct Config
{
  std::string world_frame = "map";
  std::string base_frame = "base_link";
  /// REP-105: the robot's odometry frame; tf is world -> odom, computed from the robot's
  /// odom -> base. Empty: a robot without odometry, tf is world -> base directly.
  std::string odom_frame = "odom";
  std::vector<Anchor> anchors;     ///< order = autoencoder input order
  std::string model;               ///< resolved path of the ONNX model, empty for none
  PipelineParams params;           ///< mode, mapping, noise, gating, initialisation
  BaseFrameParams base;            ///< tag_offset (lever arm), the odom heading fit
  NodeOptions node;                ///< ROS drivers only
  /// The paper's constants and behaviour (no robust weighting, no recovery, no site
  /// calibration from the model's sidecar) for every key the configuration does not set.
  bool paper_defaults = false;
  std::set<std::string> explicit_keys;  ///< keys the file (or an override) set itself
};

/// Parses YAML text. Relative model paths are resolved against `base_dir`. Unknown keys,
/// wrong types and invalid values throw ConfigError naming `origin` and the key.
Config parseConfig(const std::string& yaml_text, const std::string& origin, const std::string& base_dir);

/// The same from a parsed YAML mapping (e.g. the ROS layer's parameters, key by key).
Config parseConfig(const YAML::Node& root, const std::string& origin, const std::string& base_dir);

/// Reads and parses a configuration file (model paths relative to the file's folder).
Config loadConfigFile(const std::string& path);

/// Sets one key as if it were in the file (`value` is YAML, e.g. "9" or "static"), then
/// re-validates. Relative model paths are taken as given. Throws ConfigError.
void applyConfigOverride(Config& config, const std::string& key, const std::string& value);

/// The model the configuration asks for, loaded and checked against its anchors, or
/// nullopt when `model` is empty. Throws ModelError.
std::optional<Autoencoder> loadConfiguredModel(const Config& config);

/// Applies a model's site calibration (sidecar format 2) to every calibrated key that the
/// configuration does not set itself; nothing with paper_defaults or without a
/// calibration. Returns the keys it set. Throws ConfigError if the result is invalid.
std::vector<std::string> applyModelCalibration(Config& config, const AutoencoderMetadata& model);

/// What a driver does when the configured model cannot be used (missing or malformed
/// file, other anchors): the one decision in which the drivers may differ.
enum class ModelErrorPolicy
{
  kRefuse,     ///< throw the ModelError (the nodelet with require_model; replay_bag in a novelty mode)
  kRunStatic,  ///< run in static mode and report the error (the nodelet's default)
};

/// A pipeline assembled from a configuration, and what went into it.
struct AssembledPipeline
{
  NoveltyPipeline pipeline;
  Config config;                        ///< in force: the model's calibration applied, mode static if degraded
  std::vector<std::string> calibrated;  ///< the keys the model's sidecar set
  std::string model_error;              ///< why the configured model is not in use ("" = it is, or none is set)
};

/// The one way every driver (nodelet, node, replay_bag) builds its pipeline: the model
/// (if `model` is set) is loaded and checked against the anchors, its site calibration
/// applied to the keys the configuration does not set (applyModelCalibration). When the
/// model cannot be used, kRefuse throws the ModelError; kRunStatic runs in static mode
/// (the calibration still comes from the sidecar when the sidecar alone is readable and
/// for the same anchors) and reports the error in `model_error`. A novelty mode without a
/// `model` is such an error too. Throws ConfigError for an invalid configuration.
AssembledPipeline assemblePipeline(Config config, ModelErrorPolicy policy);

/// A model to swap into a running pipeline (NoveltyPipeline::replaceModel), loaded and
/// checked like the one at start-up.
struct ModelSwap
{
  Autoencoder model;
  PipelineParams params;                ///< the parameters with this model (see prepareModelSwap)
  std::vector<std::string> calibrated;  ///< the keys its sidecar set
};

/// Loads `model_path` (its sidecar's format, the OpenCV forward pass, the anchors of
/// `user_config`) and the parameters that go with it: `in_force` (the running ones, with
/// what reconfigure changed) except every calibrated key that `user_config` (the user's
/// configuration, before any sidecar) does not set, which takes the new sidecar's value,
/// or the user configuration's (default) when that sidecar does not calibrate it: the same
/// rule as at start-up (applyModelCalibration), so that nothing of the old model's
/// calibration stays. Throws ModelError or ConfigError naming the file; changes nothing.
ModelSwap prepareModelSwap(const Config& user_config, const PipelineParams& in_force, const std::string& model_path);

/// assemblePipeline(config, kRefuse).pipeline.
NoveltyPipeline makePipeline(Config config);
}  // namespace uwb_novelty_ekf
