// score_ranges: runs an autoencoder model (ONNX + sidecar) through the same C++ runner as
// the filter on a CSV of range vectors, and writes the reconstruction and novelty scores.
//
//   score_ranges --model MODEL.onnx --input RANGES.csv --output SCORES.csv
//
// RANGES.csv: a header with the model's anchor ids (in any order), one row of ranges (m)
// per line. SCORES.csv: recon_<id>... then score_<id>..., in the model's input order.
#include "uwb_novelty_ekf/autoencoder.h"
#include "uwb_novelty_ekf/errors.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

namespace
{
std::vector<std::string> splitCsv(const std::string& line)
{
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ','))
    out.push_back(cell);
  return out;
}

int usage(const char* why)
{
  std::cerr << (why ? std::string("error: ") + why + "\n" : std::string())
            << "usage: score_ranges --model MODEL.onnx --input RANGES.csv --output SCORES.csv\n";
  return why ? 2 : 0;
}
}  // namespace

int main(int argc, char** argv)
{
  std::string model_path, input_path, output_path;
  for (int i = 1; i < argc; ++i)
  {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h")
      return usage(nullptr);
    if (i + 1 >= argc)
      return usage(("missing value after " + a).c_str());
    if (a == "--model")
      model_path = argv[++i];
    else if (a == "--input")
      input_path = argv[++i];
    else if (a == "--output")
      output_path = argv[++i];
    else
      return usage(("unknown option " + a).c_str());
  }
  if (model_path.empty() || input_path.empty() || output_path.empty())
    return usage("--model, --input and --output are required");
  try
  {
    uwb_novelty_ekf::Autoencoder ae = uwb_novelty_ekf::Autoencoder::load(model_path);
    const auto& ids = ae.metadata().anchor_ids;
    std::ifstream in(input_path);
    if (!in)
      throw std::runtime_error(input_path + ": cannot open");
    std::string line;
    std::getline(in, line);
    const std::vector<std::string> header = splitCsv(line);
    std::vector<std::size_t> column(ids.size());
    for (std::size_t i = 0; i < ids.size(); ++i)
    {
      const auto it = std::find(header.begin(), header.end(), ids[i]);
      if (it == header.end())
        throw std::runtime_error(input_path + ": no column for anchor '" + ids[i] + "' of the model");
      column[i] = static_cast<std::size_t>(it - header.begin());
    }
    std::ofstream out(output_path);
    if (!out)
      throw std::runtime_error(output_path + ": cannot write");
    for (const char* prefix : {"recon_", "score_"})
      for (std::size_t i = 0; i < ids.size(); ++i)
        out << (prefix == std::string("recon_") && i == 0 ? "" : ",") << prefix << ids[i];
    out << "\n";
    std::vector<double> ranges(ids.size()), recon(ids.size()), scores(ids.size());
    std::size_t row = 1;
    while (std::getline(in, line))
    {
      ++row;
      if (line.empty())
        continue;
      const std::vector<std::string> cells = splitCsv(line);
      for (std::size_t i = 0; i < ids.size(); ++i)
      {
        if (column[i] >= cells.size())
          throw std::runtime_error(input_path + ":" + std::to_string(row) + ": too few columns");
        ranges[i] = std::stod(cells[column[i]]);
      }
      ae.run(ranges.data(), recon.data(), scores.data());
      char buf[64];
      for (std::size_t i = 0; i < ids.size(); ++i)
      {
        std::snprintf(buf, sizeof(buf), "%s%.9g", i ? "," : "", recon[i]);
        out << buf;
      }
      for (std::size_t i = 0; i < ids.size(); ++i)
      {
        std::snprintf(buf, sizeof(buf), ",%.9g", scores[i]);
        out << buf;
      }
      out << "\n";
    }
  }
  catch (const std::exception& e)
  {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
