#include "yaml_values.h"

#include <fstream>
#include <sstream>

namespace uwb_novelty_ekf::detail
{
YAML::Node parseYaml(const std::string& text, const std::string& origin)
{
  try
  {
    return YAML::Load(text);
  }
  catch (const YAML::Exception& e)
  {
    throw ConfigError(origin + ": not valid YAML (line " + std::to_string(e.mark.line + 1) + ", column " +
                      std::to_string(e.mark.column + 1) + ": " + e.msg + ")");
  }
}

std::string readTextFile(const std::string& path)
{
  std::ifstream in(path, std::ios::binary);
  if (!in)
    throw ConfigError(path + ": cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<double> readNumbers(const YAML::Node& node, const std::string& what)
{
  if (node.IsScalar())
    return {readScalar<double>(node, what, "a number or a list of numbers")};
  if (!node.IsSequence())
    throw ConfigError(what + ": expected a list of numbers");
  std::vector<double> out;
  for (std::size_t i = 0; i < node.size(); ++i)
    out.push_back(readScalar<double>(node[i], what + "[" + std::to_string(i) + "]", "a number"));
  return out;
}

std::vector<std::string> readStrings(const YAML::Node& node, const std::string& what)
{
  if (!node.IsSequence())
    throw ConfigError(what + ": expected a list of strings");
  std::vector<std::string> out;
  for (std::size_t i = 0; i < node.size(); ++i)
    out.push_back(readScalar<std::string>(node[i], what + "[" + std::to_string(i) + "]", "a string"));
  return out;
}
}  // namespace uwb_novelty_ekf::detail
