#include "yaml_reader.h"

#include <opencv2/core.hpp>

#include "uwb_novelty_ekf/errors.h"

#include <fstream>
#include <sstream>

namespace uwb_novelty_ekf::detail
{
cv::FileStorage openYamlText(const std::string& text, const std::string& origin)
{
  std::string source = text;
  if (source.rfind("%YAML", 0) != 0)
    source = "%YAML 1.0\n---\n" + source;
  cv::FileStorage fs;
  try
  {
    fs.open(source, cv::FileStorage::READ | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_YAML);
  }
  catch (const cv::Exception& e)
  {
    throw ConfigError(origin + ": not valid YAML (" + e.err + ")");
  }
  if (!fs.isOpened())
    throw ConfigError(origin + ": not valid YAML");
  if (!fs.root().isMap())
    throw ConfigError(origin + ": the top level must be a mapping of keys to values");
  return fs;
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

std::vector<double> readNumbers(const cv::FileNode& node, const std::string& what)
{
  std::vector<double> out;
  if (node.isReal() || node.isInt())
  {
    out.push_back(node.real());
    return out;
  }
  if (!node.isSeq())
    throw ConfigError(what + ": expected a list of numbers");
  for (std::size_t i = 0; i < node.size(); ++i)
  {
    const cv::FileNode item = node[static_cast<int>(i)];
    if (!(item.isReal() || item.isInt()))
      throw ConfigError(what + "[" + std::to_string(i) + "]: expected a number");
    out.push_back(item.real());
  }
  return out;
}

std::vector<std::string> readStrings(const cv::FileNode& node, const std::string& what)
{
  if (!node.isSeq())
    throw ConfigError(what + ": expected a list of strings");
  std::vector<std::string> out;
  for (std::size_t i = 0; i < node.size(); ++i)
  {
    const cv::FileNode item = node[static_cast<int>(i)];
    if (item.isString())
      out.push_back(item.string());
    else if (item.isInt())  // an unquoted numeric id such as 1 or 101
      out.push_back(std::to_string(static_cast<int>(item)));
    else
      throw ConfigError(what + "[" + std::to_string(i) + "]: expected a string");
  }
  return out;
}
}  // namespace uwb_novelty_ekf::detail
