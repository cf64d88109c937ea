#include "uwb_novelty_ekf/ros/parameters.h"

#include "uwb_novelty_ekf/errors.h"

#include <ros/package.h>
#include <yaml-cpp/yaml.h>

#include <set>

namespace uwb_novelty_ekf
{
namespace
{
// Read from the node's private namespace by the libraries the ROS layer uses, not by us.
const std::set<std::string> kLibraryParameters = {
    "diagnostic_period",  // diagnostic_updater::Updater
};
constexpr char kPackageScheme[] = "package://";

/// A parameter-server value as the YAML node the core's schema reads: the same types
/// (bool, int, double, string, lists, mappings) without a round trip through text.
YAML::Node toNode(XmlRpc::XmlRpcValue& v)
{
  switch (v.getType())
  {
    case XmlRpc::XmlRpcValue::TypeBoolean: return YAML::Node(static_cast<bool>(v));
    case XmlRpc::XmlRpcValue::TypeInt: return YAML::Node(static_cast<int>(v));
    case XmlRpc::XmlRpcValue::TypeDouble: return YAML::Node(static_cast<double>(v));
    case XmlRpc::XmlRpcValue::TypeString: return YAML::Node(static_cast<std::string>(v));
    case XmlRpc::XmlRpcValue::TypeArray:
    {
      YAML::Node list(YAML::NodeType::Sequence);
      for (int i = 0; i < v.size(); ++i)
        list.push_back(toNode(v[i]));
      return list;
    }
    case XmlRpc::XmlRpcValue::TypeStruct:
    {
      YAML::Node map(YAML::NodeType::Map);
      for (auto& member : v)
        map[member.first] = toNode(member.second);
      return map;
    }
    default: return YAML::Node();
  }
}

using DoubleParam = NoveltyEkfConfig::ParamDescription<double>;

/// The core's entry of a numeric .cfg parameter; a .cfg entry without one is a
/// programming error that the parameter gtest catches.
const ScalarParameter& coreParameter(const std::string& name)
{
  const ScalarParameter* p = findScalarParameter(name);
  if (!p)
    throw std::logic_error("cfg/NoveltyEkf.cfg: '" + name + "' is not a scalar parameter of the core");
  return *p;
}

template <typename F>
void forEachNumber(F&& f)
{
  for (const auto& d : NoveltyEkfConfig::__getParamDescriptions__())
    if (const auto number = boost::dynamic_pointer_cast<const DoubleParam>(d))
      f(*number, coreParameter(number->name));
}
}  // namespace

std::string resolveModelPath(const std::string& path, const std::string& parameter)
{
  if (path.empty() || path.front() == '/')
    return path;
  if (path.rfind(kPackageScheme, 0) == 0)
  {
    const std::string rest = path.substr(sizeof(kPackageScheme) - 1);
    const std::size_t slash = rest.find('/');
    if (slash == std::string::npos || slash == 0 || slash + 1 == rest.size())
      throw ConfigError(parameter + ": '" + path + "' is not package://PACKAGE/PATH");
    const std::string package = rest.substr(0, slash);
    const std::string folder = ros::package::getPath(package);
    if (folder.empty())
      throw ConfigError(parameter + ": '" + path + "': package '" + package + "' not found (ROS_PACKAGE_PATH)");
    return folder + rest.substr(slash);
  }
  throw ConfigError(parameter + ": '" + path +
                    "' is a relative path, which would resolve against the nodelet manager's working "
                    "directory: give an absolute path or package://PACKAGE/PATH (launch files: $(find PACKAGE)/PATH)");
}

Config readParameters(const ros::NodeHandle& private_nh, XmlRpc::XmlRpcValue* user_settings)
{
  XmlRpc::XmlRpcValue params, users;
  YAML::Node config(YAML::NodeType::Map);
  const std::string ns = private_nh.getNamespace();
  if (private_nh.getParam(ns, params) && params.getType() == XmlRpc::XmlRpcValue::TypeStruct)
  {
    XmlRpc::XmlRpcValue written, earlier;
    if (params.hasMember(kWrittenByNode))
      written = params[kWrittenByNode];
    if (params.hasMember(kUserSettings))
      earlier = params[kUserSettings];
    const bool any_written = written.getType() == XmlRpc::XmlRpcValue::TypeStruct;
    const bool any_earlier = earlier.getType() == XmlRpc::XmlRpcValue::TypeStruct;
    for (auto& [key, given] : params)
    {
      if (kLibraryParameters.count(key) || key == kWrittenByNode || key == kUserSettings)
        continue;
      XmlRpc::XmlRpcValue value = given;
      if (any_written && written.hasMember(key) && written[key] == value)
      {
        // The node's own value: the user's of the last start, if it was theirs.
        if (!any_earlier || !earlier.hasMember(key))
          continue;
        value = earlier[key];
      }
      users[key] = value;
      if (key == "model")
      {
        if (value.getType() != XmlRpc::XmlRpcValue::TypeString)
          throw ConfigError(private_nh.resolveName(key) + ": expected a path (string)");
        config[key] = resolveModelPath(static_cast<std::string>(value), private_nh.resolveName(key));
        continue;
      }
      config[key] = toNode(value);
    }
  }
  if (user_settings)
    *user_settings = users;
  return parseConfig(config, "parameters of " + ns, "/");
}

std::vector<Anchor> readAnchorParameter(const ros::NodeHandle& private_nh)
{
  XmlRpc::XmlRpcValue anchors;
  if (!private_nh.getParam("anchors", anchors))
    throw ConfigError(private_nh.resolveName("anchors") + ": not set");
  YAML::Node config(YAML::NodeType::Map);
  config["anchors"] = toNode(anchors);
  config["mode"] = "static";  // only the anchors are read here
  return parseConfig(config, "parameter " + private_nh.resolveName("anchors"), "/").anchors;
}

void recordUserSettings(const ros::NodeHandle& private_nh, const XmlRpc::XmlRpcValue& user_settings)
{
  private_nh.deleteParam(kUserSettings);
  if (user_settings.getType() == XmlRpc::XmlRpcValue::TypeStruct)
    private_nh.setParam(kUserSettings, user_settings);
}

NoveltyEkfConfig reconfigureBound(bool maximum)
{
  NoveltyEkfConfig bound = maximum ? NoveltyEkfConfig::__getMax__() : NoveltyEkfConfig::__getMin__();
  forEachNumber([&](const DoubleParam& d, const ScalarParameter& p) { bound.*(d.field) = maximum ? p.max : p.min; });
  return bound;
}

void toReconfigure(const PipelineParams& params, NoveltyEkfConfig& cfg)
{
  cfg.mode = toString(params.mode);
  forEachNumber([&](const DoubleParam& d, const ScalarParameter& p) { cfg.*(d.field) = p.get(params); });
}

PipelineParams fromReconfigure(const NoveltyEkfConfig& cfg, PipelineParams params)
{
  params.mode = parseFilterMode(cfg.mode);
  forEachNumber([&](const DoubleParam& d, const ScalarParameter& p) { p.field(params) = cfg.*(d.field); });
  return params;
}
}  // namespace uwb_novelty_ekf
