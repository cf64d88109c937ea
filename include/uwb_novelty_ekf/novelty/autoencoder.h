// Runs the novelty autoencoder (ONNX, through OpenCV dnn) on one vector of ranges.
#pragma once

#include <opencv2/core/mat.hpp>
#include <opencv2/dnn/dnn.hpp>

#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace uwb_novelty_ekf
{
/// The sidecar YAML next to a model (MODEL.yaml for MODEL.onnx), written by
/// train_autoencoder. Inputs are normalised per anchor: (r - range_min) / (range_max - range_min).
/// What train_autoencoder calibrated from the site's nominal data (sidecar format 2):
/// configuration values that replace the built-in defaults (the paper's lab constants)
/// unless the configuration sets them itself.
struct ModelCalibration
{
  std::string source;                                   ///< "ground_truth" or "self_calibration" (before: "innovations")
  std::vector<std::pair<std::string, double>> values;   ///< configuration key -> value
  std::vector<double> anchor_bias;                      ///< m, per input (may be empty)
  std::vector<double> anchor_scale;                     ///< per input (may be empty)
  std::vector<double> range_model_uncertainty;          ///< groups of 2 x inputs (may be empty)
};

struct AutoencoderMetadata
{
  int format_version = 1;
  std::vector<std::string> anchor_ids;  ///< input order
  std::vector<double> range_min;        ///< m, per input
  std::vector<double> range_max;        ///< m, per input
  std::optional<ModelCalibration> calibration;  ///< absent in format 1 sidecars
};

/// The configuration keys a sidecar's `calibration` may set (besides the lists anchor_bias,
/// anchor_scale and range_model_uncertainty).
const std::vector<std::string>& calibratedKeys();

/// Not thread-safe (cv::dnn::Net is not): one instance per filter, used under its lock.
class Autoencoder
{
public:
  /// Loads `onnx_path` with cv::dnn::readNetFromONNX and its sidecar (`sidecar_path`, or
  /// the ONNX path with the extension replaced by .yaml when empty). Runs one forward pass
  /// to check that the network's output size equals the sidecar's input size.
  /// Throws ModelError naming the file and what is wrong.
  static Autoencoder load(const std::string& onnx_path, const std::string& sidecar_path = "");

  /// The sidecar path used for a model path when none is given.
  static std::string defaultSidecarPath(const std::string& onnx_path);

  /// Reads and checks a sidecar alone (no network): normalisation and calibration.
  /// Throws ModelError naming the file and what is wrong.
  static AutoencoderMetadata readMetadata(const std::string& sidecar_path);

  /// Throws ModelError (naming the model file) unless the model's anchor ids equal
  /// `configured_ids`, in the same order.
  void checkAnchors(const std::vector<std::string>& configured_ids) const;

  std::size_t inputSize() const { return meta_.anchor_ids.size(); }
  const AutoencoderMetadata& metadata() const { return meta_; }
  const std::string& modelPath() const { return onnx_path_; }

  /// One forward pass. `ranges_m` has inputSize() ranges in metres in model order;
  /// writes the de-normalised reconstruction (m) and the per-anchor novelty score
  /// |reconstructed - input| in normalised units. No allocation after the first call.
  void run(const double* ranges_m, double* reconstructed_m, double* scores);

private:
  Autoencoder() = default;

  std::string onnx_path_;
  AutoencoderMetadata meta_;
  cv::dnn::Net net_;
  cv::Mat input_;   // 1 x N, CV_32F
  cv::Mat output_;  // 1 x N, CV_32F
};
}  // namespace uwb_novelty_ekf
