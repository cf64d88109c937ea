#include "uwb_novelty_ekf/geometry/anchors.h"
#include "uwb_novelty_ekf/errors.h"

#include <gtest/gtest.h>

#include <limits>

using namespace uwb_novelty_ekf;

namespace
{
std::vector<Anchor> square()
{
  return {{"A0", {0, 0, 1}}, {"A1", {4, 0, 1}}, {"A2", {4, 3, 1}}, {"A3", {0, 3, 1}}};
}

std::string errorOf(std::vector<Anchor> anchors)
{
  try
  {
    AnchorSet set(std::move(anchors));
  }
  catch (const ConfigError& e)
  {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(AnchorSet, KeepsOrderAndFindsIds)
{
  const AnchorSet set(square());
  ASSERT_EQ(set.size(), 4u);
  EXPECT_EQ(set.ids(), (std::vector<std::string>{"A0", "A1", "A2", "A3"}));
  EXPECT_EQ(set.indexOf("A2").value(), 2u);
  EXPECT_FALSE(set.indexOf("A9").has_value());
  EXPECT_DOUBLE_EQ(set[1].position.x(), 4.0);
}

TEST(AnchorSet, RejectsFewerThanThree)
{
  auto a = square();
  a.resize(2);
  EXPECT_NE(errorOf(a).find("at least 3"), std::string::npos);
}

TEST(AnchorSet, RejectsDuplicateIdNamingBothEntries)
{
  auto a = square();
  a[3].id = "A1";
  const std::string e = errorOf(a);
  EXPECT_NE(e.find("anchors[3]"), std::string::npos) << e;
  EXPECT_NE(e.find("'A1'"), std::string::npos) << e;
  EXPECT_NE(e.find("anchors[1]"), std::string::npos) << e;
}

TEST(AnchorSet, RejectsEmptyIdAndNonFiniteCoordinates)
{
  auto a = square();
  a[2].id = "";
  EXPECT_NE(errorOf(a).find("anchors[2]: empty id"), std::string::npos);
  a = square();
  a[1].position.z() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(errorOf(a).find("'A1'"), std::string::npos);
  a[1].position.z() = std::numeric_limits<double>::infinity();
  EXPECT_NE(errorOf(a).find("non-finite"), std::string::npos);
}

TEST(AnchorSet, RejectsCollinearAnchorsEvenAtDifferentHeights)
{
  const std::vector<Anchor> line = {{"A0", {0, 0, 1}}, {"A1", {2, 1, 2}}, {"A2", {4, 2, 3}}, {"A3", {6, 3, 0.5}}};
  EXPECT_NE(errorOf(line).find("collinear"), std::string::npos);
}
