// The ROS layer's parameter adapter: the private namespace's parameters into the core's
// configuration schema, key by key, and dynamic_reconfigure's view of the same schema.
#pragma once

#include "uwb_novelty_ekf/NoveltyEkfConfig.h"
#include "uwb_novelty_ekf/configuration/config_file.h"

#include <ros/node_handle.h>

#include <string>

namespace uwb_novelty_ekf
{
/// Private sub-namespaces where the node records what it wrote into its own namespace (the
/// reconfigure server writes every key there), with the values it wrote, and the user's
/// own settings as they were when it started.
constexpr char kWrittenByNode[] = "written_by_node";
constexpr char kUserSettings[] = "user_settings";

/// Reads the configuration from `private_nh`, one parameter per configuration key
/// (loaded there from the YAML file with rosparam, or set one by one). Parameters that
/// the libraries under the node read from the same namespace (diagnostic_updater's
/// `diagnostic_period`) are left to them. `model` takes an absolute path or a
/// package://PKG/PATH URL; a relative path (which would resolve against the nodelet
/// manager's working directory) is refused. A parameter whose value is the one the node
/// itself wrote there last time (kWrittenByNode: a respawn finds the reconfigure server's
/// values and a model error's mode static) is not the user's setting: the user's value of
/// that start applies (kUserSettings), or none, so that the defaults, a new model's sidecar
/// and a model that now loads apply. `user_settings` (optional): the user's settings read,
/// for recordUserSettings(). Throws ConfigError naming the parameter.
Config readParameters(const ros::NodeHandle& private_nh, XmlRpc::XmlRpcValue* user_settings = nullptr);
/// The anchors as `~anchors` has them now (validated as the configuration's; a live model
/// swap takes re-surveyed positions from there). Throws ConfigError naming the parameter.
std::vector<Anchor> readAnchorParameter(const ros::NodeHandle& private_nh);
/// Records the user's settings of this start (readParameters) under kUserSettings.
void recordUserSettings(const ros::NodeHandle& private_nh, const XmlRpc::XmlRpcValue& user_settings);

/// package://PKG/PATH -> the absolute path in PKG's folder; absolute paths unchanged;
/// anything else (a relative path, an unknown package) throws ConfigError naming
/// `parameter`.
std::string resolveModelPath(const std::string& path, const std::string& parameter);

/// dynamic_reconfigure's ranges: the core's bounds (scalarParameters()). The .cfg
/// declares none, so that the server never clamps a request; the nodelet publishes these
/// as the ranges and refuses values outside them through the core's validation.
NoveltyEkfConfig reconfigureBound(bool maximum);

/// The parameters in force as a reconfigure configuration, and a request applied to
/// them (validated by the pipeline, not here). Every numeric .cfg entry is a scalar
/// parameter of the core, copied by its key.
void toReconfigure(const PipelineParams& params, NoveltyEkfConfig& cfg);
PipelineParams fromReconfigure(const NoveltyEkfConfig& cfg, PipelineParams params);
}  // namespace uwb_novelty_ekf
