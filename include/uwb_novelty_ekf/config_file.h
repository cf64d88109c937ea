// The configuration file (YAML) shared by the nodelet, the launch files and the tools.
// Schema: interfaces.md; every key and its default: README.md "Configuration".
#pragma once

#include "uwb_novelty_ekf/anchors.h"
#include "uwb_novelty_ekf/autoencoder.h"
#include "uwb_novelty_ekf/pipeline.h"

#include <optional>
#include <string>
#include <vector>

namespace uwb_novelty_ekf
{
struct Config
{
  std::string world_frame = "map";
  std::string base_frame = "base_link";
  std::string odom_frame;          ///< empty: publish world -> base directly
  std::vector<Anchor> anchors;     ///< order = autoencoder input order
  std::string model;               ///< resolved path of the ONNX model, empty for none
  PipelineParams params;           ///< mode, mapping, noise, gating, initialisation
};

/// Parses YAML text. Relative model paths are resolved against `base_dir`. Unknown keys,
/// wrong types and invalid values throw ConfigError naming `origin` and the key.
Config parseConfig(const std::string& yaml_text, const std::string& origin, const std::string& base_dir);

/// Reads and parses a configuration file (model paths relative to the file's folder).
Config loadConfigFile(const std::string& path);

/// Sets one key as if it were in the file (`value` is YAML, e.g. "9" or "static"), then
/// re-validates. Relative model paths are taken as given. Throws ConfigError.
void applyConfigOverride(Config& config, const std::string& key, const std::string& value);

/// The model the configuration asks for, loaded and checked against its anchors, or
/// nullopt when `model` is empty. Throws ModelError.
std::optional<Autoencoder> loadConfiguredModel(const Config& config);

/// The pipeline of a configuration: validated anchors, parameters and model.
/// Throws ConfigError or ModelError.
NoveltyPipeline makePipeline(const Config& config);

/// Every key the configuration file accepts, in documentation order.
const std::vector<std::string>& configKeys();
}  // namespace uwb_novelty_ekf
