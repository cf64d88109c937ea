// Fixed UWB anchors: ids and 3D positions in the world frame.
#pragma once

#include <Eigen/Core>

#include <cstddef>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

namespace uwb_novelty_ekf
{
struct Anchor
{
  std::string id;
  Eigen::Vector3d position;  ///< world frame, metres
};

/// A validated, ordered set of anchors. The order is the order of the autoencoder's
/// inputs. Construction throws ConfigError when there are fewer than 3 anchors, an empty
/// or repeated id, a non-finite coordinate, or when all anchors are collinear in the
/// x-y plane (then the planar position is not observable from ranges).
class AnchorSet
{
public:
  AnchorSet() = default;
  explicit AnchorSet(std::vector<Anchor> anchors);

  std::size_t size() const { return anchors_.size(); }
  const Anchor& operator[](std::size_t i) const { return anchors_[i]; }
  const std::vector<Anchor>& anchors() const { return anchors_; }
  std::vector<std::string> ids() const;

  /// Index of the anchor with this id, or nullopt for an unknown id.
  std::optional<std::size_t> indexOf(const std::string& id) const;
  /// m, the smallest |anchor z - tag_height| (inf without anchors): no range from a tag at
  /// that height is shorter, whatever its position in the plane.
  double shortestRange(double tag_height) const;

private:
  std::vector<Anchor> anchors_;
  std::unordered_map<std::string, std::size_t> index_;
};
}  // namespace uwb_novelty_ekf
