// list_parameters: the core's table of scalar parameters (key, default, bounds), which the
// validation, the configuration reader and dynamic_reconfigure read. The README's bounds
// table is this tool's Markdown output, and the Python side reads its defaults from here;
// a pytest checks both.
#include "uwb_novelty_ekf/pipeline.h"

#include <boost/program_options.hpp>

#include <cstdio>
#include <iostream>
#include <string>

int main(int argc, char** argv)
{
  namespace po = boost::program_options;
  std::string format;
  po::options_description d("options");
  d.add_options()("help,h", "this text")(
      "format", po::value(&format)->default_value("yaml")->value_name("yaml|markdown"),
      "yaml: KEY: {default: D, min: LO, max: HI} per line; markdown: a table");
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
    std::cout << "usage: list_parameters [--format yaml|markdown]\n\n"
                 "The scalar configuration parameters of the core: default and valid (closed) range.\n\n"
              << d;
    return vm.count("help") ? 0 : 2;
  }
  if (format == "markdown")
    std::printf("| key | default | min | max |\n|---|---|---|---|\n");
  for (const uwb_novelty_ekf::ScalarParameter& p : uwb_novelty_ekf::scalarParameters())
    if (format == "markdown")
      std::printf("| `%s` | %g | %g | %g |\n", p.key, p.defaultValue(), p.min, p.max);
    else
      std::printf("%s: {default: %.17g, min: %.17g, max: %.17g}\n", p.key, p.defaultValue(), p.min, p.max);
  return 0;
}
