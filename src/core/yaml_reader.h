// Internal: YAML reading through cv::FileStorage (no extra YAML library in the core).
#pragma once

#include <opencv2/core/persistence.hpp>

#include <string>
#include <vector>

namespace uwb_novelty_ekf::detail
{
/// OpenCV's parser rejects block sequences that are not indented under their key
/// ("key:\n- item", PyYAML's and rosparam's default style) and comments after plain
/// scalars, and wraps integers beyond 32 bits. Drops comments, re-indents such sequences
/// by two spaces per level and writes plain integers of ten or more digits as reals;
/// everything else is left as written.
std::string indentBlockSequences(const std::string& text);

/// Opens YAML text with cv::FileStorage (after indentBlockSequences). OpenCV's parser insists on a "%YAML" directive
/// on the first line, which hand-written and rosparam-dumped files do not have: it is
/// added when missing. Throws ConfigError (prefixed with `origin`) on a parse error.
cv::FileStorage openYamlText(const std::string& text, const std::string& origin);

/// Reads a whole file; throws ConfigError naming the file if it cannot be read.
std::string readTextFile(const std::string& path);

/// A sequence of numbers or a single number as a vector; throws ConfigError naming `what`.
std::vector<double> readNumbers(const cv::FileNode& node, const std::string& what);

/// A sequence of strings; throws ConfigError naming `what`.
std::vector<std::string> readStrings(const cv::FileNode& node, const std::string& what);
}  // namespace uwb_novelty_ekf::detail
