#include "yaml_reader.h"

#include <opencv2/core.hpp>

#include "uwb_novelty_ekf/errors.h"

#include <fstream>
#include <regex>
#include <sstream>

namespace uwb_novelty_ekf::detail
{
namespace
{
struct Line
{
  std::size_t indent;
  std::string content;  // without the indentation
};

// The line without its comment: a '#' at the start or after a blank, outside quotes.
std::string withoutComment(const std::string& line)
{
  char quote = 0;
  for (std::size_t i = 0; i < line.size(); ++i)
  {
    const char ch = line[i];
    if (quote)
    {
      if (ch == quote)
        quote = 0;
    }
    else if (ch == '"' || ch == '\'')
      quote = ch;
    else if (ch == '#' && (i == 0 || line[i - 1] == ' ' || line[i - 1] == '\t'))
    {
      std::size_t end = i;
      while (end > 0 && (line[end - 1] == ' ' || line[end - 1] == '\t'))
        --end;
      return line.substr(0, end);
    }
  }
  return line;
}

// Indentation of the key on a line ("key:" or "- key:" or "- - key:"), and whether the
// line is a key that opens a block (nothing after the colon but a comment).
bool opensBlock(const Line& line, std::size_t& key_indent)
{
  std::string c = line.content;
  while (!c.empty() && (c.back() == ' ' || c.back() == '\r'))
    c.pop_back();
  key_indent = line.indent;
  while (c.rfind("- ", 0) == 0)
  {
    c.erase(0, 2);
    key_indent += 2;
  }
  return !c.empty() && c.back() == ':';
}

// OpenCV reads an integer literal into an int: 1000000000000 would wrap to -727379968.
// Plain integers of ten digits or more become reals ("1000000000000.0"); quoted ones
// (strings) are left alone.
std::string widenLongIntegers(const std::string& content)
{
  static const std::regex long_integer(R"((^|[\s\[,:])(-?\d{10,})(?=\s*([,\]}]|$)))");
  return std::regex_replace(content, long_integer, "$1$2.0");
}
}  // namespace

std::string indentBlockSequences(const std::string& text)
{
  std::vector<Line> lines;
  std::size_t start = 0;
  while (start <= text.size())
  {
    std::size_t end = text.find('\n', start);
    if (end == std::string::npos)
      end = text.size();
    const std::string raw = withoutComment(text.substr(start, end - start));
    const std::size_t indent = raw.find_first_not_of(' ');
    lines.push_back(indent == std::string::npos ? Line{0, ""} : Line{indent, widenLongIntegers(raw.substr(indent))});
    start = end + 1;
  }
  std::string out;
  std::vector<std::size_t> open;  // indentation of the indentless sequences we are in
  bool prev_opens = false;
  std::size_t prev_key_indent = 0;
  for (const Line& line : lines)
  {
    if (line.content.empty())
    {
      out += "\n";
      continue;
    }
    const bool item = line.content == "-" || line.content.rfind("- ", 0) == 0;
    while (!open.empty() && (line.indent < open.back() || (line.indent == open.back() && !item)))
      open.pop_back();
    if (prev_opens && item && line.indent == prev_key_indent)
      open.push_back(line.indent);
    out += std::string(line.indent + 2 * open.size(), ' ') + line.content + "\n";
    prev_opens = opensBlock(line, prev_key_indent);
  }
  return out;
}

cv::FileStorage openYamlText(const std::string& text, const std::string& origin)
{
  std::string source = indentBlockSequences(text);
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
