#include "uwb_novelty_ekf/novelty/autoencoder.h"
#include "uwb_novelty_ekf/errors.h"

#include "test_helpers.h"

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <cstdio>
#include <fstream>

using namespace uwb_novelty_ekf;

namespace
{
const std::vector<std::string> kIds = {"A0", "A1", "A2", "A3", "A4", "A5"};

std::vector<std::vector<double>> readMatrix(const std::string& key)
{
  return YAML::LoadFile(test::dataPath("test_autoencoder_reference.yaml"))[key].as<std::vector<std::vector<double>>>();
}

std::string writeTemp(const std::string& name, const std::string& content)
{
  const std::string path = ::testing::TempDir() + name;
  std::ofstream(path) << content;
  return path;
}

std::string loadError(const std::string& onnx, const std::string& sidecar)
{
  try
  {
    Autoencoder::load(onnx, sidecar);
  }
  catch (const ModelError& e)
  {
    return e.what();
  }
  return "";
}

const std::string kOnnx = test::dataPath("test_autoencoder.onnx");
}  // namespace

// The reference vectors were computed by PyTorch (test/generate_test_model.py).
TEST(Autoencoder, ReproducesPyTorchOutputs)
{
  Autoencoder ae = Autoencoder::load(kOnnx);
  ASSERT_EQ(ae.inputSize(), 6u);
  const auto inputs = readMatrix("inputs_m");
  const auto outputs = readMatrix("outputs_normalised");
  ASSERT_EQ(inputs.size(), 6u);
  ASSERT_EQ(outputs.size(), inputs.size());
  const auto& meta = ae.metadata();
  for (std::size_t k = 0; k < inputs.size(); ++k)
  {
    std::vector<double> recon(6), scores(6);
    ae.run(inputs[k].data(), recon.data(), scores.data());
    for (std::size_t i = 0; i < 6; ++i)
    {
      const double span = meta.range_max[i] - meta.range_min[i];
      const double normalised_in = (inputs[k][i] - meta.range_min[i]) / span;
      EXPECT_NEAR((recon[i] - meta.range_min[i]) / span, outputs[k][i], 1e-5) << "sample " << k << " anchor " << i;
      EXPECT_NEAR(scores[i], std::abs(outputs[k][i] - normalised_in), 1e-5);
    }
  }
}

TEST(Autoencoder, ScoresABiasedAnchorHigherThanNominalOnes)
{
  // Samples 3..5 of the reference carry +0.8 m on anchor A2.
  Autoencoder ae = Autoencoder::load(kOnnx);
  const auto inputs = readMatrix("inputs_m");
  for (std::size_t k = 3; k < 6; ++k)
  {
    std::vector<double> recon(6), scores(6);
    ae.run(inputs[k].data(), recon.data(), scores.data());
    for (std::size_t i = 0; i < 6; ++i)
    {
      if (i != 2)
      {
        EXPECT_GT(scores[2], scores[i]) << "sample " << k;
      }
    }
  }
}

TEST(Autoencoder, AcceptsMatchingAnchorsAndNamesAMismatch)
{
  Autoencoder ae = Autoencoder::load(kOnnx);
  EXPECT_NO_THROW(ae.checkAnchors(kIds));
  auto swapped = kIds;
  std::swap(swapped[0], swapped[1]);
  try
  {
    ae.checkAnchors(swapped);
    FAIL() << "expected ModelError";
  }
  catch (const ModelError& e)
  {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("test_autoencoder.onnx"), std::string::npos) << msg;
    EXPECT_NE(msg.find("[A0, A1, A2, A3, A4, A5]"), std::string::npos) << msg;
    EXPECT_NE(msg.find("[A1, A0, A2, A3, A4, A5]"), std::string::npos) << msg;
  }
}

TEST(Autoencoder, MissingFilesAreNamed)
{
  EXPECT_NE(loadError("/nonexistent/model.onnx", "").find("/nonexistent/model.onnx"), std::string::npos);
  const std::string e = loadError(kOnnx, "/nonexistent/sidecar.yaml");
  EXPECT_NE(e.find("/nonexistent/sidecar.yaml"), std::string::npos) << e;
}

TEST(Autoencoder, DefaultSidecarReplacesTheExtension)
{
  EXPECT_EQ(Autoencoder::defaultSidecarPath("/a/b/lab.onnx"), "/a/b/lab.yaml");
  EXPECT_EQ(Autoencoder::defaultSidecarPath("/a.b/model"), "/a.b/model.yaml");
}

TEST(Autoencoder, MalformedSidecarsAreRejectedWithTheReason)
{
  const std::string no_ids = writeTemp("no_ids.yaml", "normalization: {range_min: 0.0, range_max: 8.0}\n");
  EXPECT_NE(loadError(kOnnx, no_ids).find("anchor_ids"), std::string::npos);

  const std::string bad_norm =
      writeTemp("bad_norm.yaml", "anchor_ids: [A0, A1, A2, A3, A4, A5]\nnormalization: {range_min: 8.0, range_max: 1.0}\n");
  EXPECT_NE(loadError(kOnnx, bad_norm).find("range_min < range_max"), std::string::npos);

  const std::string wrong_len = writeTemp(
      "wrong_len.yaml", "anchor_ids: [A0, A1, A2, A3, A4, A5]\nnormalization: {range_min: [0, 0], range_max: [8, 8]}\n");
  EXPECT_NE(loadError(kOnnx, wrong_len).find("2/2 entries for 6 anchors"), std::string::npos);

  const std::string garbage = writeTemp("garbage.yaml", "anchor_ids: [A0, [unclosed\n");
  EXPECT_NE(loadError(kOnnx, garbage).find("garbage.yaml"), std::string::npos);
}

TEST(Autoencoder, InputSizeMismatchBetweenSidecarAndNetworkIsAnError)
{
  const std::string five =
      writeTemp("five.yaml", "anchor_ids: [A0, A1, A2, A3, A4]\nnormalization: {range_min: 0.0, range_max: 8.0}\n");
  const std::string e = loadError(kOnnx, five);
  EXPECT_NE(e.find("test_autoencoder.onnx"), std::string::npos) << e;
  EXPECT_NE(e.find("5"), std::string::npos) << e;
}

TEST(Autoencoder, ANetworkSmallerThanItsSidecarIsAnError)
{
  // test/data/size_mismatch.onnx has 4 inputs; its sidecar lists 6 anchors.
  const std::string e = loadError(test::dataPath("size_mismatch.onnx"), "");
  EXPECT_NE(e.find("size_mismatch.onnx"), std::string::npos) << e;
  EXPECT_NE(e.find("6"), std::string::npos) << e;
}

TEST(Autoencoder, AFileThatIsNotOnnxIsAnError)
{
  const std::string fake = writeTemp("fake.onnx", "this is not a protobuf");
  const std::string sidecar =
      writeTemp("fake.yaml", "anchor_ids: [A0, A1, A2]\nnormalization: {range_min: 0.0, range_max: 8.0}\n");
  EXPECT_NE(loadError(fake, sidecar).find("fake.onnx"), std::string::npos);
}
