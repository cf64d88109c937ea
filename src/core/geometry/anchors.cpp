#include "uwb_novelty_ekf/geometry/anchors.h"

#include "uwb_novelty_ekf/errors.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace uwb_novelty_ekf
{
namespace
{
// Below this triangle area (m^2) for every triple, the anchors are treated as collinear:
// a planar fix would then be ill-conditioned across the line.
constexpr double kMinTriangleArea = 1e-3;
constexpr double kMaxCoordinate = 1e6;  // m
}  // namespace

AnchorSet::AnchorSet(std::vector<Anchor> anchors) : anchors_(std::move(anchors))
{
  if (anchors_.size() < 3)
  {
    throw ConfigError("anchors: at least 3 anchors are needed for a planar fix, got " +
                      std::to_string(anchors_.size()));
  }
  for (std::size_t i = 0; i < anchors_.size(); ++i)
  {
    const Anchor& a = anchors_[i];
    const std::string where = "anchors[" + std::to_string(i) + "]";
    if (a.id.empty())
      throw ConfigError(where + ": empty id");
    if (!a.position.allFinite() || a.position.cwiseAbs().maxCoeff() > kMaxCoordinate)
      throw ConfigError(where + " (id '" + a.id + "'): position has a non-finite coordinate or one beyond 1e6 m");
    if (!index_.emplace(a.id, i).second)
      throw ConfigError(where + ": duplicate id '" + a.id + "' (also anchors[" +
                        std::to_string(index_.at(a.id)) + "])");
  }
  double max_area = 0.0;
  for (std::size_t i = 0; i < anchors_.size(); ++i)
    for (std::size_t j = i + 1; j < anchors_.size(); ++j)
      for (std::size_t k = j + 1; k < anchors_.size(); ++k)
      {
        const Eigen::Vector2d u = (anchors_[j].position - anchors_[i].position).head<2>();
        const Eigen::Vector2d v = (anchors_[k].position - anchors_[i].position).head<2>();
        max_area = std::max(max_area, 0.5 * std::abs(u.x() * v.y() - u.y() * v.x()));
      }
  if (max_area < kMinTriangleArea)
    throw ConfigError("anchors: all anchors are collinear in the x-y plane; the planar "
                      "position is not observable");
}

std::vector<std::string> AnchorSet::ids() const
{
  std::vector<std::string> out;
  out.reserve(anchors_.size());
  for (const Anchor& a : anchors_)
    out.push_back(a.id);
  return out;
}

std::optional<std::size_t> AnchorSet::indexOf(const std::string& id) const
{
  const auto it = index_.find(id);
  if (it == index_.end())
    return std::nullopt;
  return it->second;
}

double AnchorSet::shortestRange(double tag_height) const
{
  double shortest = std::numeric_limits<double>::infinity();
  for (const Anchor& a : anchors_)
    shortest = std::min(shortest, std::abs(a.position.z() - tag_height));
  return shortest;
}
}  // namespace uwb_novelty_ekf
