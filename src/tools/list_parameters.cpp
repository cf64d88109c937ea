// list_parameters: the core's table of scalar parameters (key, default, bounds, unit,
// reconfigure level, the paper's value, whether the site calibration sets it, one line of
// doc), which the validation, the configuration reader, paper_defaults and
// dynamic_reconfigure read; with --node, the table of the nodelet's and node's numeric
// options. doc/configuration.md's two tables are this tool's Markdown output, and the Python side
// reads its defaults from here; a pytest checks both.
#include "uwb_novelty_ekf/configuration/config_file.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"

#include <boost/program_options.hpp>
#include <yaml-cpp/yaml.h>

#include <cstdio>
#include <iostream>
#include <string>

namespace
{
using uwb_novelty_ekf::NodeParameter;
using uwb_novelty_ekf::nodeParameters;
using uwb_novelty_ekf::ScalarParameter;
using uwb_novelty_ekf::scalarParameters;

std::string unitOrDash(const char* unit) { return *unit ? unit : "-"; }

void printMarkdown()
{
  std::printf("| key | default | min | max | unit | reconfigure level | paper | cal. | meaning |\n"
              "|---|---|---|---|---|---|---|---|---|\n");
  for (const ScalarParameter& p : scalarParameters())
  {
    const std::string level = p.level ? std::to_string(p.level) : "start-up";
    char paper[32] = "-";
    if (p.isPaperConstant())
      std::snprintf(paper, sizeof paper, "%g", p.paper);
    std::printf("| `%s` | %g | %g | %g | %s | %s | %s | %s | %s |\n", p.key, p.defaultValue(), p.min, p.max,
                unitOrDash(p.unit).c_str(), level.c_str(), paper, p.calibrated ? "yes" : "", p.doc);
  }
}

void printYaml()
{
  YAML::Emitter out;
  out.SetDoublePrecision(17);
  out << YAML::BeginMap;
  for (const ScalarParameter& p : scalarParameters())
  {
    out << YAML::Key << p.key << YAML::Value << YAML::Flow << YAML::BeginMap;
    out << YAML::Key << "default" << YAML::Value << p.defaultValue() << YAML::Key << "min" << YAML::Value << p.min
        << YAML::Key << "max" << YAML::Value << p.max << YAML::Key << "unit" << YAML::Value << p.unit << YAML::Key
        << "level" << YAML::Value << p.level << YAML::Key << "paper" << YAML::Value;
    if (p.isPaperConstant())
      out << p.paper;
    else
      out << YAML::Null;
    out << YAML::Key << "calibrated" << YAML::Value << p.calibrated << YAML::Key << "doc" << YAML::Value << p.doc
        << YAML::EndMap;
  }
  out << YAML::EndMap;
  std::printf("%s\n", out.c_str());
}
void printNodeMarkdown()
{
  std::printf("| key | default | min | max | unit | meaning |\n|---|---|---|---|---|---|\n");
  for (const NodeParameter& p : nodeParameters())
    std::printf("| `%s` | %g | %g | %g | %s | %s |\n", p.key, p.defaultValue(), p.min, p.max, unitOrDash(p.unit).c_str(),
                p.doc);
}

void printNodeYaml()
{
  YAML::Emitter out;
  out.SetDoublePrecision(17);
  out << YAML::BeginMap;
  for (const NodeParameter& p : nodeParameters())
    out << YAML::Key << p.key << YAML::Value << YAML::Flow << YAML::BeginMap << YAML::Key << "default" << YAML::Value
        << p.defaultValue() << YAML::Key << "min" << YAML::Value << p.min << YAML::Key << "max" << YAML::Value << p.max
        << YAML::Key << "integer" << YAML::Value << p.integer << YAML::Key << "unit" << YAML::Value << p.unit
        << YAML::Key << "doc" << YAML::Value << p.doc << YAML::EndMap;
  out << YAML::EndMap;
  std::printf("%s\n", out.c_str());
}
}  // namespace

int main(int argc, char** argv)
{
  namespace po = boost::program_options;
  std::string format;
  po::options_description d("options");
  d.add_options()("help,h", "this text")(
      "format", po::value(&format)->default_value("yaml")->value_name("yaml|markdown"),
      "yaml: KEY: {default, min, max, unit, level, paper, calibrated, doc} per key; markdown: doc/configuration.md's table")(
      "node", "the nodelet's and node's numeric options instead (yaml: {default, min, max, integer, unit, doc})");
  po::variables_map vm;
  try
  {
    po::store(po::parse_command_line(argc, argv, d), vm);
    po::notify(vm);
  }
  catch (const po::error& e)
  {
    std::cerr << "list_parameters: error: " << e.what() << "\n";
    return 2;
  }
  if (vm.count("help") || (format != "yaml" && format != "markdown"))
  {
    std::cout << "usage: list_parameters [--format yaml|markdown] [--node]\n\n"
                 "The scalar configuration parameters of the core: default, valid (closed) range, unit,\n"
                 "dynamic_reconfigure level (0: read at start-up only), the paper's value (what\n"
                 "paper_defaults restores; none: not one of its constants), whether a model's site\n"
                 "calibration sets it, and what it means. --node: the nodelet's and node's numeric options\n"
                 "(default, closed range, integer or not, unit, meaning).\n\n"
              << d;
    return vm.count("help") ? 0 : 2;
  }
  const bool node = vm.count("node") > 0;
  if (format == "markdown")
    node ? printNodeMarkdown() : printMarkdown();
  else
    node ? printNodeYaml() : printYaml();
  return 0;
}
