#include "uwb_novelty_ekf/novelty/autoencoder.h"

#include "uwb_novelty_ekf/errors.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"
#include "../configuration/yaml_values.h"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>

namespace uwb_novelty_ekf
{
namespace
{
std::string joinIds(const std::vector<std::string>& ids)
{
  std::string s = "[";
  for (std::size_t i = 0; i < ids.size(); ++i)
    s += (i ? ", " : "") + ids[i];
  return s + "]";
}

ModelCalibration readCalibration(const YAML::Node& node, const std::string& path, std::size_t n)
{
  if (!node.IsMap())
    throw ConfigError(path + ": calibration: expected a mapping");
  ModelCalibration c;
  for (const auto& entry : node)
  {
    const std::string key = entry.first.as<std::string>();
    const std::string where = path + ": calibration." + key;
    if (key == "source")
      c.source = detail::readScalar<std::string>(entry.second, where, "a string");
    else if (key == "anchor_bias" || key == "anchor_scale")
    {
      std::vector<double>& values = key == "anchor_bias" ? c.anchor_bias : c.anchor_scale;
      values = detail::readNumbers(entry.second, where);
      if (values.size() != n)
        throw ConfigError(where + ": one value per anchor (" + std::to_string(n) + "), got " +
                          std::to_string(values.size()));
    }
    else if (key == "range_model_uncertainty")
    {
      c.range_model_uncertainty = detail::readNumbers(entry.second, where);
      if (n == 0 || c.range_model_uncertainty.size() % (2 * n) != 0)
        throw ConfigError(where + ": groups of two values per anchor (" + std::to_string(2 * n) + " each), got " +
                          std::to_string(c.range_model_uncertainty.size()));
    }
    else if (std::find(calibratedKeys().begin(), calibratedKeys().end(), key) != calibratedKeys().end())
    {
      const double v = detail::readScalar<double>(entry.second, where, "one finite number");
      if (!std::isfinite(v))
        throw ConfigError(where + ": expected one finite number");
      c.values.emplace_back(key, v);
    }
    else if (key != "report")  // free-form: what the trainer measured, for people
      throw ConfigError(where + ": unknown calibration key");
  }
  return c;
}

AutoencoderMetadata readSidecar(const std::string& path)
{
  std::string text;
  try
  {
    text = detail::readTextFile(path);
  }
  catch (const ConfigError&)
  {
    throw ModelError(path + ": cannot open the model's sidecar metadata file");
  }
  AutoencoderMetadata meta;
  try
  {
    const YAML::Node root = detail::parseYaml(text, path);
    if (!root.IsMap())
      throw ConfigError(path + ": the top level must be a mapping");
    if (!root["anchor_ids"])
      throw ConfigError(path + ": missing key 'anchor_ids'");
    meta.anchor_ids = detail::readStrings(root["anchor_ids"], path + ": anchor_ids");
    const YAML::Node norm = root["normalization"];
    if (!norm || !norm.IsMap())
      throw ConfigError(path + ": missing mapping 'normalization'");
    if (!norm["range_min"] || !norm["range_max"])
      throw ConfigError(path + ": normalization needs range_min and range_max");
    meta.range_min = detail::readNumbers(norm["range_min"], path + ": normalization.range_min");
    meta.range_max = detail::readNumbers(norm["range_max"], path + ": normalization.range_max");
    if (root["format_version"])
      meta.format_version = detail::readScalar<int>(root["format_version"], path + ": format_version", "an integer");
    if (root["calibration"])
      meta.calibration = readCalibration(root["calibration"], path, meta.anchor_ids.size());
  }
  catch (const ConfigError& e)
  {
    throw ModelError(e.what());
  }
  const std::size_t n = meta.anchor_ids.size();
  if (n == 0)
    throw ModelError(path + ": anchor_ids is empty");
  // A single value applies to every input (global normalisation).
  for (auto* v : {&meta.range_min, &meta.range_max})
    if (v->size() == 1)
      v->assign(n, v->front());
  if (meta.range_min.size() != n || meta.range_max.size() != n)
    throw ModelError(path + ": normalization has " + std::to_string(meta.range_min.size()) + "/" +
                     std::to_string(meta.range_max.size()) + " entries for " + std::to_string(n) +
                     " anchors");
  for (std::size_t i = 0; i < n; ++i)
    if (!std::isfinite(meta.range_min[i]) || !std::isfinite(meta.range_max[i]) ||
        !(meta.range_max[i] > meta.range_min[i]))
      throw ModelError(path + ": normalization for anchor '" + meta.anchor_ids[i] +
                       "' needs finite range_min < range_max");
  return meta;
}
}  // namespace

const std::vector<std::string>& calibratedKeys()
{
  static const std::vector<std::string> keys = [] {
    std::vector<std::string> out;
    for (const ScalarParameter& p : scalarParameters())
      if (p.calibrated)
        out.emplace_back(p.key);
    return out;
  }();
  return keys;
}

AutoencoderMetadata Autoencoder::readMetadata(const std::string& sidecar_path)
{
  return readSidecar(sidecar_path);
}

std::string Autoencoder::defaultSidecarPath(const std::string& onnx_path)
{
  const std::size_t slash = onnx_path.find_last_of('/');
  const std::size_t dot = onnx_path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash))
    return onnx_path + ".yaml";
  return onnx_path.substr(0, dot) + ".yaml";
}

Autoencoder Autoencoder::load(const std::string& onnx_path, const std::string& sidecar_path)
{
  if (!std::ifstream(onnx_path).good())
    throw ModelError(onnx_path + ": model file not found or not readable");
  Autoencoder ae;
  ae.onnx_path_ = onnx_path;
  ae.meta_ = readSidecar(sidecar_path.empty() ? defaultSidecarPath(onnx_path) : sidecar_path);
  try
  {
    ae.net_ = cv::dnn::readNetFromONNX(onnx_path);
  }
  catch (const cv::Exception& e)
  {
    throw ModelError(onnx_path + ": OpenCV dnn cannot load the ONNX model (" + e.err + ")");
  }
  if (ae.net_.empty())
    throw ModelError(onnx_path + ": OpenCV dnn loaded an empty network");
  ae.net_.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
  ae.net_.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);

  const int n = static_cast<int>(ae.inputSize());
  ae.input_ = cv::Mat(1, n, CV_32F, cv::Scalar(0.5f));
  try
  {
    ae.net_.setInput(ae.input_);
    ae.net_.forward(ae.output_);
  }
  catch (const cv::Exception& e)
  {
    throw ModelError(onnx_path + ": forward pass with " + std::to_string(n) +
                     " inputs (the sidecar's anchor count) failed: the network's input size "
                     "does not match (" + e.err + ")");
  }
  if (static_cast<int>(ae.output_.total()) != n)
    throw ModelError(onnx_path + ": the network outputs " + std::to_string(ae.output_.total()) +
                     " values but the sidecar lists " + std::to_string(n) + " anchors");
  if (!cv::checkRange(ae.output_))
    throw ModelError(onnx_path + ": the network's output for a mid-range input is not finite (corrupt weights?)");
  return ae;
}

void Autoencoder::checkAnchors(const std::vector<std::string>& configured_ids) const
{
  if (configured_ids != meta_.anchor_ids)
    throw ModelError(onnx_path_ + ": the model was trained for anchors " + joinIds(meta_.anchor_ids) +
                     " (in this order) but the configuration has " + joinIds(configured_ids));
}

void Autoencoder::run(const double* ranges_m, double* reconstructed_m, double* scores)
{
  const std::size_t n = inputSize();
  float* in = input_.ptr<float>();
  for (std::size_t i = 0; i < n; ++i)
    in[i] = static_cast<float>((ranges_m[i] - meta_.range_min[i]) / (meta_.range_max[i] - meta_.range_min[i]));
  net_.setInput(input_);
  net_.forward(output_);
  const float* out = output_.ptr<float>();
  for (std::size_t i = 0; i < n; ++i)
  {
    const double span = meta_.range_max[i] - meta_.range_min[i];
    reconstructed_m[i] = meta_.range_min[i] + static_cast<double>(out[i]) * span;
    scores[i] = std::abs(static_cast<double>(out[i]) - static_cast<double>(in[i]));
  }
}
}  // namespace uwb_novelty_ekf
