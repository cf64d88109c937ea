// score_ranges: runs an autoencoder model (ONNX + sidecar) through the same C++ runner as
// the filter on a CSV of range vectors, and writes the reconstruction and novelty scores.
//
//   score_ranges --model MODEL.onnx --input RANGES.csv --output SCORES.csv
//
// RANGES.csv: a header with the model's anchor ids (in any order), one row of ranges (m)
// per line. SCORES.csv: recon_<id>... then score_<id>..., in the model's input order.
#include "uwb_novelty_ekf/novelty/autoencoder.h"
#include "uwb_novelty_ekf/errors.h"

#include <boost/program_options.hpp>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

namespace
{
namespace po = boost::program_options;

std::vector<std::string> splitCsv(const std::string& line)
{
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ','))
    out.push_back(cell);
  return out;
}

struct Options
{
  std::string model, input, output;
};

Options parse(int argc, char** argv)
{
  Options o;
  po::options_description d("options");
  d.add_options()("help,h", "this text")("model", po::value(&o.model)->required()->value_name("MODEL.onnx"),
                                          "the model (its sidecar MODEL.yaml next to it)")(
      "input", po::value(&o.input)->required()->value_name("RANGES.csv"),
      "a header with the model's anchor ids (any order), one row of ranges (m) per line")(
      "output", po::value(&o.output)->required()->value_name("SCORES.csv"),
      "recon_<id>... then score_<id>..., in the model's input order");
  po::variables_map vm;
  try
  {
    po::store(po::parse_command_line(argc, argv, d), vm);
    if (vm.count("help"))
    {
      std::cout << "usage: score_ranges --model MODEL.onnx --input RANGES.csv --output SCORES.csv\n\n"
                   "Runs the model through the filter's C++ runner (OpenCV dnn) on every row.\n\n"
                << d;
      std::exit(0);
    }
    po::notify(vm);
  }
  catch (const po::error& e)
  {
    std::cerr << "score_ranges: error: " << e.what() << " (score_ranges --help for the options)\n";
    std::exit(2);
  }
  return o;
}

/// The input column of each of the model's anchors.
std::vector<std::size_t> columnsOf(const std::vector<std::string>& ids, const std::string& header_line,
                                   const std::string& path)
{
  const std::vector<std::string> header = splitCsv(header_line);
  std::vector<std::size_t> column(ids.size());
  for (std::size_t i = 0; i < ids.size(); ++i)
  {
    const auto it = std::find(header.begin(), header.end(), ids[i]);
    if (it == header.end())
      throw std::runtime_error(path + ": no column for anchor '" + ids[i] + "' of the model");
    column[i] = static_cast<std::size_t>(it - header.begin());
  }
  return column;
}

void writeRow(std::ostream& out, const std::vector<double>& recon, const std::vector<double>& scores)
{
  char buf[64];
  for (std::size_t i = 0; i < recon.size(); ++i)
  {
    std::snprintf(buf, sizeof(buf), "%s%.9g", i ? "," : "", recon[i]);
    out << buf;
  }
  for (double s : scores)
  {
    std::snprintf(buf, sizeof(buf), ",%.9g", s);
    out << buf;
  }
  out << "\n";
}
}  // namespace

int main(int argc, char** argv)
{
  const Options opt = parse(argc, argv);
  try
  {
    uwb_novelty_ekf::Autoencoder ae = uwb_novelty_ekf::Autoencoder::load(opt.model);
    const auto& ids = ae.metadata().anchor_ids;
    std::ifstream in(opt.input);
    if (!in)
      throw std::runtime_error(opt.input + ": cannot open");
    std::string line;
    std::getline(in, line);
    const std::vector<std::size_t> column = columnsOf(ids, line, opt.input);
    std::ofstream out(opt.output);
    if (!out)
      throw std::runtime_error(opt.output + ": cannot write");
    for (const char* prefix : {"recon_", "score_"})
      for (std::size_t i = 0; i < ids.size(); ++i)
        out << (prefix == std::string("recon_") && i == 0 ? "" : ",") << prefix << ids[i];
    out << "\n";
    std::vector<double> ranges(ids.size()), recon(ids.size()), scores(ids.size());
    for (std::size_t row = 2; std::getline(in, line); ++row)
    {
      if (line.empty())
        continue;
      const std::vector<std::string> cells = splitCsv(line);
      for (std::size_t i = 0; i < ids.size(); ++i)
      {
        if (column[i] >= cells.size())
          throw std::runtime_error(opt.input + ":" + std::to_string(row) + ": too few columns");
        ranges[i] = std::stod(cells[column[i]]);
      }
      ae.run(ranges.data(), recon.data(), scores.data());
      writeRow(out, recon, scores);
    }
  }
  catch (const std::exception& e)
  {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
