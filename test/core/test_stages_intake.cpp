// The pipeline's first stages on their own: the range intake (stamps, validation, the
// odometry's plausibility) and the initialiser (the trilateration window and its fix).
#include "uwb_novelty_ekf/pipeline/initialiser.h"
#include "uwb_novelty_ekf/pipeline/range_intake.h"
#include "uwb_novelty_ekf/pipeline/reorder_buffer.h"

#include "test_helpers.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

using namespace uwb_novelty_ekf;

namespace
{
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

AnchorSet testAnchors() { return AnchorSet(test::testConfig().anchors); }

/// Outcomes of `ranges` after validation, and the intake that made them.
std::vector<RangeOutcome> validated(RangeIntake& intake, const std::vector<RangeInput>& ranges,
                                    double max_range = 100.0)
{
  std::vector<RangeOutcome> out;
  intake.validate(testAnchors(), ranges, max_range, out);
  return out;
}
}  // namespace

TEST(RangeIntake, StampVerdicts)
{
  RangeIntake intake(6);
  EXPECT_EQ(intake.checkStamp(kNaN, false, 1.0), StampVerdict::kInvalid);
  EXPECT_EQ(intake.checkStamp(5.0, true, 1.0), StampVerdict::kEmpty);
  EXPECT_EQ(intake.checkStamp(5.0, false, 1.0), StampVerdict::kAccepted);  // the first message
  intake.accept(5.0);
  EXPECT_EQ(intake.checkStamp(5.0, false, 1.0), StampVerdict::kAccepted);  // the same stamp again
  EXPECT_EQ(intake.checkStamp(4.5, false, 1.0), StampVerdict::kStale);
  EXPECT_EQ(intake.checkStamp(4.0, false, 1.0), StampVerdict::kStale);      // exactly time_jump_reset back
  EXPECT_EQ(intake.checkStamp(3.9, false, 1.0), StampVerdict::kTimeJump);
  EXPECT_EQ(intake.checkStamp(kNaN, true, 1.0), StampVerdict::kInvalid);   // the stamp first
  EXPECT_DOUBLE_EQ(intake.lastStamp(), 5.0);
}

TEST(RangeIntake, ValidatesEachRangeAndKeepsTheFirstOfAnAnchor)
{
  RangeIntake intake(6);
  const auto out = validated(intake, {{"A0", 3.0}, {"A9", 2.0}, {"A1", kNaN}, {"A2", -1.0}, {"A3", 150.0},
                                      {"A0", 4.0}, {"A4", 2.5}});
  ASSERT_EQ(out.size(), 7u);
  EXPECT_EQ(out[0].rejection, RangeRejection::kNone);
  EXPECT_EQ(out[1].rejection, RangeRejection::kUnknownAnchor);
  EXPECT_EQ(out[2].rejection, RangeRejection::kNonFinite);
  EXPECT_EQ(out[3].rejection, RangeRejection::kNonPositive);
  EXPECT_EQ(out[4].rejection, RangeRejection::kAboveMaxRange);
  EXPECT_EQ(out[5].rejection, RangeRejection::kDuplicateAnchor);
  EXPECT_EQ(out[6].rejection, RangeRejection::kNone);
  // Fields later stages compute are NaN; the raw range and id are kept.
  EXPECT_TRUE(std::isnan(out[0].score) && std::isnan(out[0].variance) && std::isnan(out[0].nis));
  EXPECT_EQ(out[5].anchor_id, "A0");
  EXPECT_DOUBLE_EQ(out[5].range, 4.0);
  EXPECT_EQ(intake.rangeOfAnchor()[0], 0);
  EXPECT_EQ(intake.rangeOfAnchor()[4], 6);
  EXPECT_EQ(intake.rangeOfAnchor()[1], -1);  // its range was not finite
  EXPECT_EQ(intake.anchorOfRange()[1], RangeIntake::kUnknownAnchor);
  EXPECT_EQ(intake.anchorOfRange()[5], 0u);
  // The next message starts afresh.
  validated(intake, {{"A1", 2.0}});
  EXPECT_EQ(intake.rangeOfAnchor()[0], -1);
  EXPECT_EQ(intake.rangeOfAnchor()[1], 0);
}

TEST(RangeIntake, RejectAllKeepsIdsAndValues)
{
  std::vector<RangeOutcome> out;
  RangeIntake::rejectAll({{"A0", 3.0}, {"zz", 1.0}}, RangeRejection::kStaleStamp, out);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out[1].anchor_id, "zz");
  EXPECT_EQ(out[0].rejection, RangeRejection::kStaleStamp);
  EXPECT_EQ(out[1].rejection, RangeRejection::kStaleStamp);
  EXPECT_FALSE(out[0].used);
}

TEST(RangeIntake, OdometryOfAnotherInstantOrBeyondAnyRobotIsNone)
{
  const OdometryPose good{Pose2D{1.0, 2.0, 0.3}, 10.0};
  EXPECT_TRUE(usableOdometry(good, 10.5));
  EXPECT_FALSE(usableOdometry(good, 11.5));  // more than 1 s from the ranges
  EXPECT_FALSE(usableOdometry(std::nullopt, 10.0));
  EXPECT_FALSE(usableOdometry(OdometryPose{Pose2D{2e6, 0.0, 0.0}, 10.0}, 10.0));
  EXPECT_FALSE(usableOdometry(OdometryPose{Pose2D{0.0, 0.0, kNaN}, 10.0}, 10.0));
  EXPECT_FALSE(usableOdometry(OdometryPose{Pose2D{0.0, 0.0, 0.0}, kNaN}, 10.0));
}

namespace
{
/// The initialiser fed ranges from `position` (exact, plus `bias`) of the given anchors at `stamp`.
void feed(Initialiser& init, const AnchorSet& anchors, const std::vector<std::size_t>& which,
          const Eigen::Vector2d& position, double stamp, double tag_height, double bias = 0.0)
{
  std::vector<RangeOutcome> outcomes;
  std::vector<int> range_of_anchor(anchors.size(), -1);
  for (std::size_t a : which)
  {
    RangeOutcome r;
    r.range = (Eigen::Vector3d(position.x(), position.y(), tag_height) - anchors[a].position).norm() + bias;
    range_of_anchor[a] = static_cast<int>(outcomes.size());
    outcomes.push_back(r);
  }
  init.buffer(stamp, range_of_anchor, outcomes, 1.0);
}

PipelineParams staticParams()
{
  PipelineParams p = test::testConfig().params;
  p.mode = FilterMode::kStatic;
  return p;
}

/// The range error states' tests: a compact array (3 m x 2 m), seen from 15 m away.
AnchorSet compactArray()
{
  return AnchorSet({{"C0", {0, 0, 0.5}}, {"C1", {3, 0, 2.0}}, {"C2", {3, 2, 0.5}}, {"C3", {0, 2, 2.0}}});
}
/// Static mode with 2 cm of white noise and range error states of 0.1 m.
PipelineParams errorStateParams()
{
  PipelineParams p = staticParams();
  p.static_variance = 0.02 * 0.02;
  p.ekf.range_error_sigma = 0.1;
  return p;
}
}  // namespace

TEST(Initialiser, FixesFromThreeAnchorsCombinedOverMessages)
{
  const AnchorSet anchors = testAnchors();
  const PipelineParams p = staticParams();
  Initialiser init(anchors.size());
  const Eigen::Vector2d truth(2.0, 1.2);
  feed(init, anchors, {0}, truth, 0.0, p.ekf.tag_height);
  feed(init, anchors, {2}, truth, 0.1, p.ekf.tag_height);
  EXPECT_FALSE(init.fix(anchors, p));  // two anchors so far
  feed(init, anchors, {4}, truth, 0.2, p.ekf.tag_height);
  const auto fix = init.fix(anchors, p);
  ASSERT_TRUE(fix);
  EXPECT_LT((fix->state.head<2>() - truth).norm(), 1e-6);
  EXPECT_EQ(fix->state.tail<2>(), Eigen::Vector2d::Zero());
  EXPECT_DOUBLE_EQ(fix->covariance(2, 2), p.init_velocity_stddev * p.init_velocity_stddev);
  EXPECT_GT(fix->covariance(0, 0), 0.0);
  init.clear();
  EXPECT_FALSE(init.fix(anchors, p));
}

TEST(Initialiser, ForgetsRangesOlderThanTheWindow)
{
  const AnchorSet anchors = testAnchors();
  const PipelineParams p = staticParams();
  Initialiser init(anchors.size());
  const Eigen::Vector2d truth(3.0, 1.0);
  feed(init, anchors, {0, 1}, truth, 0.0, p.ekf.tag_height);
  feed(init, anchors, {3}, truth, 1.5, p.ekf.tag_height);  // A0 and A1 are 1.5 s old: gone
  EXPECT_FALSE(init.fix(anchors, p));
  feed(init, anchors, {4, 5}, truth, 1.6, p.ekf.tag_height);
  EXPECT_TRUE(init.fix(anchors, p));
}

TEST(Initialiser, RemovesTheBiasTheUpdatesWouldAndWidensOnInconsistentRanges)
{
  const AnchorSet anchors = testAnchors();
  PipelineParams p = staticParams();
  p.static_bias = 0.3;
  Initialiser init(anchors.size());
  const Eigen::Vector2d truth(2.5, 1.5);
  feed(init, anchors, {0, 1, 2, 3, 4, 5}, truth, 0.0, p.ekf.tag_height, 0.3);
  const auto fix = init.fix(anchors, p);
  ASSERT_TRUE(fix);
  EXPECT_LT((fix->state.head<2>() - truth).norm(), 1e-6);  // the 0.3 m bias came off
  // Ranges 1 m apart from each other's geometry: residuals far above static_variance.
  Initialiser bad(anchors.size());
  std::vector<RangeOutcome> outcomes(6);
  std::vector<int> range_of_anchor = {0, 1, 2, 3, 4, 5};
  for (std::size_t a = 0; a < 6; ++a)
    outcomes[a].range = (Eigen::Vector3d(truth.x(), truth.y(), p.ekf.tag_height) - anchors[a].position).norm() +
                        (a % 2 ? 1.0 : -0.5);
  bad.buffer(0.0, range_of_anchor, outcomes, 1.0);
  const auto wide = bad.fix(anchors, p);
  ASSERT_TRUE(wide);
  const double wide_trace = wide->covariance.block(0, 0, 2, 2).trace();
  EXPECT_GT(wide_trace, 10.0 * fix->covariance.block(0, 0, 2, 2).trace());
}

// With range error states the first fix's ranges carry the anchors' persistent errors e:
// its error is G (e + white), so the fix reports G (R + sigma^2) G^T and starts the states
// of its anchors at their prior with the cross-covariance E[(fix - x)(0 - e)^T] = -sigma^2 G.
// Monte Carlo over a compact array seen from 15 m, where the errors dominate the fix.
TEST(Initialiser, WithRangeErrorStatesTheFixHoldsTheErrorsAndStartsTheirStatesCorrelated)
{
  const AnchorSet anchors = compactArray();
  const PipelineParams p = errorStateParams();
  const Eigen::Vector2d truth(15.0, 8.0);
  std::mt19937 rng(4);
  std::normal_distribution<double> unit(0.0, 1.0);
  constexpr int kDraws = 4000;
  Eigen::Matrix2d position = Eigen::Matrix2d::Zero();
  Eigen::Matrix<double, 2, 4> cross = Eigen::Matrix<double, 2, 4>::Zero();
  std::optional<InitialFix> fix;
  for (int k = 0; k < kDraws; ++k)
  {
    Initialiser init(anchors.size());
    std::vector<RangeOutcome> outcomes(4);
    Eigen::Vector4d e;
    for (std::size_t a = 0; a < 4; ++a)
    {
      e[static_cast<Eigen::Index>(a)] = p.ekf.range_error_sigma * unit(rng);
      outcomes[a].range = (Eigen::Vector3d(truth.x(), truth.y(), p.ekf.tag_height) - anchors[a].position).norm() +
                          e[static_cast<Eigen::Index>(a)] + 0.02 * unit(rng);
    }
    init.buffer(0.0, {0, 1, 2, 3}, outcomes, 1.0);
    fix = init.fix(anchors, p);
    ASSERT_TRUE(fix && fix->range_errors);
    const Eigen::Vector2d d = fix->state.head<2>() - truth;
    position += d * d.transpose() / kDraws;
    cross += d * (-e).transpose() / kDraws;
  }
  const RangeErrorStates& states = *fix->range_errors;
  EXPECT_EQ(states.anchors, (std::vector<std::size_t>{0, 1, 2, 3}));
  EXPECT_EQ(states.mean, Eigen::VectorXd::Zero(4));
  EXPECT_LT((states.covariance - Eigen::MatrixXd::Identity(4, 4) * 0.01).norm(), 1e-12);
  // The fix's own covariance is widened where its residuals exceed what it expects.
  const Eigen::Matrix2d reported = fix->covariance.topLeftCorner<2, 2>();
  EXPECT_GT(reported.trace(), 0.9 * position.trace());
  EXPECT_LT(reported.trace(), 1.5 * position.trace());
  EXPECT_LT((states.position_cross - cross).norm(), 0.1 * cross.norm()) << states.position_cross << "\n" << cross;
  // Without the states the fix is that of the white noise alone.
  PipelineParams white_only = p;
  white_only.ekf.range_error_sigma = 0.0;
  Initialiser init(anchors.size());
  std::vector<RangeOutcome> exact(4);
  for (std::size_t a = 0; a < 4; ++a)
    exact[a].range = (Eigen::Vector3d(truth.x(), truth.y(), p.ekf.tag_height) - anchors[a].position).norm();
  init.buffer(0.0, {0, 1, 2, 3}, exact, 1.0);
  const auto white = init.fix(anchors, white_only);
  ASSERT_TRUE(white);
  EXPECT_FALSE(white->range_errors);
  const double white_trace = white->covariance.topLeftCorner<2, 2>().trace();
  EXPECT_LT(white_trace, 0.1 * position.trace());
}

// A re-initialisation after the states have learnt the errors: the fix takes the ranges
// corrected by the states' means and grows only by what the states do not know; a used
// anchor without a state joins at its prior.
TEST(Initialiser, AReinitialisationUsesWhatTheStatesKnowOfTheErrors)
{
  const AnchorSet anchors = compactArray();
  const PipelineParams p = errorStateParams();
  const Eigen::Vector2d truth(15.0, 8.0);
  const Eigen::Vector4d e(0.12, -0.08, 0.05, -0.15);
  Initialiser init(anchors.size());
  std::vector<RangeOutcome> outcomes(4);
  for (std::size_t a = 0; a < 4; ++a)
    outcomes[a].range = (Eigen::Vector3d(truth.x(), truth.y(), p.ekf.tag_height) - anchors[a].position).norm() +
                        e[static_cast<Eigen::Index>(a)];
  init.buffer(0.0, {0, 1, 2, 3}, outcomes, 1.0);
  RangeErrorStates known;  // every error known to 1 mm, in another order than the anchors'
  known.anchors = {2, 0, 3, 1};
  known.mean = Eigen::Vector4d(e[2], e[0], e[3], e[1]);
  known.covariance = Eigen::Matrix4d::Identity() * 1e-6;
  const auto fresh = init.fix(anchors, p);
  const auto informed = init.fix(anchors, p, nullptr, &known);
  ASSERT_TRUE(fresh && informed && informed->range_errors);
  const double fresh_error = (fresh->state.head<2>() - truth).norm();
  const double informed_error = (informed->state.head<2>() - truth).norm();
  EXPECT_GT(fresh_error, 0.1);
  EXPECT_LT(informed_error, 1e-3);
  const double fresh_trace = fresh->covariance.topLeftCorner<2, 2>().trace();
  const double informed_trace = informed->covariance.topLeftCorner<2, 2>().trace();
  EXPECT_LT(informed_trace, 0.1 * fresh_trace);
  EXPECT_EQ(informed->range_errors->mean, known.mean);
  // Anchor 3 without a state: it joins at its prior, uncorrelated with the others.
  known.anchors = {0, 1, 2};
  known.mean = e.head<3>();
  known.covariance = Eigen::Matrix3d::Identity() * 1e-6;
  const auto partly = init.fix(anchors, p, nullptr, &known);
  ASSERT_TRUE(partly && partly->range_errors);
  const RangeErrorStates& states = *partly->range_errors;
  EXPECT_EQ(states.anchors, (std::vector<std::size_t>{0, 1, 2, 3}));
  EXPECT_DOUBLE_EQ(states.covariance(3, 3), 0.01);
  EXPECT_DOUBLE_EQ(states.covariance(0, 3), 0.0);
  EXPECT_LT(states.position_cross.col(0).norm(), 1e-4);  // a known error hardly moves with the fix
  // ... and anchor 3's, whose error is unknown, as at a first fix (-sigma^2 G: the sign too).
  ASSERT_TRUE(fresh->range_errors);
  EXPECT_LT((states.position_cross.col(3) - fresh->range_errors->position_cross.col(3)).norm(),
            0.05 * fresh->range_errors->position_cross.col(3).norm());
  EXPECT_GT(states.position_cross.col(3).norm(), 1e-2);
}

namespace
{
/// Every message `buffer` releases now (popReady), appended to `released`.
void drainReady(ReorderBuffer<int>& buffer, std::vector<int>& released)
{
  while (auto m = buffer.popReady())
    released.push_back(m->second);
}
}  // namespace

TEST(ReorderBuffer, PutsMessagesBackInStampOrderWithinTheWindow)
{
  ReorderBuffer<int> buffer(0.25, 1.0);
  std::vector<int> released;
  const auto keep = [&](double, int id) { released.push_back(id); };
  const auto drain = [&] { drainReady(buffer, released); };
  // Stamps 0.0, 0.1, 0.3 (arrived before 0.2), 0.2, 0.4, 0.5, 0.6 ...
  for (const auto& [stamp, id] : std::vector<std::pair<double, int>>{
           {0.0, 0}, {0.1, 1}, {0.3, 3}, {0.2, 2}, {0.4, 4}, {0.5, 5}, {0.6, 6}, {0.7, 7}})
  {
    EXPECT_EQ(buffer.push(stamp, stamp, id, keep), ReorderVerdict::kHeld);
    drain();
  }
  EXPECT_EQ(released, (std::vector<int>{0, 1, 2, 3, 4}));  // 0.5 waits for 0.75
  // 0.35 is older than 0.4, already released: too late.
  EXPECT_EQ(buffer.push(0.35, 0.35, 99, keep), ReorderVerdict::kTooLate);
  EXPECT_EQ(buffer.size(), 3u);
  while (auto m = buffer.popOldest())
    released.push_back(m->second);
  EXPECT_EQ(released, (std::vector<int>{0, 1, 2, 3, 4, 5, 6, 7}));
}

TEST(ReorderBuffer, AStrayFarBehindIsDroppedAndAJumpBackConfirmedByTheMessagesAfterItStartsANewStream)
{
  ReorderBuffer<int> buffer(0.25, 1.0);
  std::vector<int> released;
  double now = 100.0;  // s, the arrival clock: one message every 0.1 s unless said
  const auto keep = [&](double, int id) { released.push_back(id); };
  const auto push = [&](double stamp, int id, double dt = 0.1) {
    now += dt;
    const ReorderVerdict v = buffer.push(stamp, now, id, keep);
    drainReady(buffer, released);
    return v;
  };
  int id = 0;
  for (; id < 30; ++id)  // 0.0 ... 2.9 s
    push(0.1 * id, id);
  // One message 3 s back (a driver replaying its buffer): kept aside, then dropped as a
  // stray once the stream goes on; nothing released early, nothing restarted.
  EXPECT_EQ(push(-0.1, 1000), ReorderVerdict::kBehind);
  EXPECT_EQ(buffer.takeStrays(), 0u);
  EXPECT_EQ(push(3.0, id++), ReorderVerdict::kHeld);
  EXPECT_EQ(buffer.takeStrays(), 1u);
  // A replayed epoch of a one-message-per-anchor driver, all of one stamp: strays too.
  for (int anchor = 0; anchor < 6; ++anchor)
    EXPECT_EQ(push(0.5, 2000 + anchor, 0.001), ReorderVerdict::kBehind);
  EXPECT_EQ(push(3.1, id++), ReorderVerdict::kHeld);
  EXPECT_EQ(buffer.takeStrays(), 6u);
  // A replayed buffer of 2 s of stamps, sent within 10 ms: it agrees with itself but
  // arrives far faster than its stamps advance: strays.
  for (int k = 0; k < 20; ++k)
    EXPECT_EQ(push(0.1 * k, 2100 + k, 0.0005), ReorderVerdict::kBehind);
  EXPECT_EQ(push(3.2, id++), ReorderVerdict::kHeld);
  EXPECT_EQ(buffer.takeStrays(), 20u);
  EXPECT_TRUE(std::none_of(released.begin(), released.end(), [](int i) { return i >= 1000; }));
  const std::size_t old_stream = released.size();
  // A looping bag: the messages after the jump agree with it. The old stream's held
  // messages are released first, then the new stream's from its first message.
  const int confirmations = static_cast<int>(ReorderBuffer<int>::kJumpConfirmations);
  for (int k = 0; k + 1 < confirmations; ++k)
    EXPECT_EQ(push(0.1 * k, 3000 + k), ReorderVerdict::kBehind);
  EXPECT_EQ(released.size(), old_stream);
  EXPECT_EQ(push(0.1 * (confirmations - 1), 3000 + confirmations - 1), ReorderVerdict::kNewStream);
  EXPECT_EQ(released[old_stream + 2], id - 1);  // the old stream's newest, released by the jump
  for (int k = 0; k < 10; ++k)
    EXPECT_EQ(push(0.1 * (confirmations + k), 4000 + k), ReorderVerdict::kHeld);
  buffer.flush(keep);
  EXPECT_EQ(buffer.takeStrays(), 0u);
  const std::vector<int> new_stream(std::find(released.begin(), released.end(), 3000), released.end());
  ASSERT_EQ(new_stream.size(), static_cast<std::size_t>(confirmations) + 10);
  for (int k = 0; k < confirmations; ++k)
    EXPECT_EQ(new_stream[static_cast<std::size_t>(k)], 3000 + k);  // none of the confirming messages lost
  // Unconfirmed at the end of the input: strays.
  EXPECT_EQ(push(-10.0, 5000), ReorderVerdict::kBehind);
  buffer.flush(keep);
  EXPECT_EQ(buffer.takeStrays(), 1u);
}

TEST(ReorderBuffer, AJumpBackByLittleMoreThanTheTimeJumpIsConfirmedAndLosesNothing)
{
  // The new stream's second message is within the time jump of the old one (1.3 s back,
  // time jump 1 s): too late on its own, but of the stream kept aside.
  ReorderBuffer<int> buffer(-1.0, 1.0);
  std::vector<int> released;
  double now = 0.0;
  const auto keep = [&](double, int id) { released.push_back(id); };
  for (int k = 0; k < 50; ++k)
  {
    buffer.push(0.1 * k, now += 0.1, k, keep);
    drainReady(buffer, released);
  }
  buffer.flush(keep);
  const double back = 4.9 - 1.3;
  std::vector<ReorderVerdict> verdicts;
  for (int k = 0; k < 20; ++k)
  {
    verdicts.push_back(buffer.push(back + 0.1 * k, now += 0.1, 100 + k, keep));
    drainReady(buffer, released);
  }
  buffer.flush(keep);
  EXPECT_EQ(std::count(verdicts.begin(), verdicts.end(), ReorderVerdict::kNewStream), 1);
  EXPECT_EQ(std::count(verdicts.begin(), verdicts.end(), ReorderVerdict::kTooLate), 0);
  EXPECT_EQ(buffer.takeStrays(), 0u);
  const std::vector<int> new_stream(std::find(released.begin(), released.end(), 100), released.end());
  EXPECT_EQ(new_stream.size(), 20u);
}

TEST(ReorderBuffer, TheBufferAndThePipelineAgreeOnAStampExactlyOneTimeJumpBehind)
{
  // 2.2 s is not a binary fraction: both ask isFarBehind, so the buffer's "too late" is
  // the pipeline's "stale", never its jump back.
  const double time_jump = 2.2;
  const double last = 1.6e9 + 0.1 * 37;
  for (const double stamp : {last - time_jump, std::nextafter(last - time_jump, 0.0),
                             std::nextafter(last - time_jump, 2e9)})
  {
    ReorderBuffer<int> buffer(0.0, time_jump);
    buffer.push(last, last, 0, [](double, int) {});
    ASSERT_TRUE(buffer.popReady());
    const ReorderVerdict v = buffer.push(stamp, last + 0.1, 1, [](double, int) {});
    EXPECT_EQ(v == ReorderVerdict::kTooLate, !isFarBehind(last, stamp, time_jump)) << stamp;
    EXPECT_EQ(v == ReorderVerdict::kBehind, isFarBehind(last, stamp, time_jump)) << stamp;
  }
}

TEST(ReorderBuffer, EqualStampsKeepTheirArrivalOrderAndTheDerivedWindowIsTwiceTheMedianInterval)
{
  ReorderBuffer<int> buffer(-1.0, 1.0);
  EXPECT_EQ(buffer.window(), 0.0);  // nothing known of the rate yet
  int id = 0;
  std::vector<int> released;  // before the rate is known, the silence rule releases them at once
  for (int cycle = 0; cycle < 20; ++cycle)
    for (int anchor = 0; anchor < 3; ++anchor)  // one range per message, a cycle's anchors stamped alike
      buffer.push(0.1 * cycle, 0.1 * cycle, id++, [&](double, int i) { released.push_back(i); });
  EXPECT_NEAR(buffer.window(), 0.2, 1e-12);  // the positive intervals are the cycles' 0.1 s
  while (auto m = buffer.popOldest())
    released.push_back(m->second);
  for (int i = 0; i < id; ++i)
    EXPECT_EQ(released[static_cast<std::size_t>(i)], i);
  ReorderBuffer<int> off(0.0, 1.0);  // 0: arrival order, each message released at once
  off.push(1.0, 1.0, 1, [](double, int) {});
  EXPECT_TRUE(off.popReady());
}

TEST(OdometryTrack, AStampThatDoesNotAdvanceIsRefusedAndCounted)
{
  OdometryTrack track;
  EXPECT_TRUE(track.add(0.0, Pose2D{0.0, 0.0, 0.0}));
  for (int i = 0; i < 200000; ++i)
    EXPECT_FALSE(track.add(0.0, Pose2D{0.01 * i, 0.0, 0.0}));  // a driver that leaves its stamp at 0
  EXPECT_EQ(track.size(), 1u);
  EXPECT_EQ(track.refused(), 200000u);
  EXPECT_FALSE(track.add(kNaN, Pose2D{}));
  EXPECT_TRUE(track.add(0.02, Pose2D{1.0, 0.0, 0.0}));
  EXPECT_EQ(track.size(), 2u);
}

TEST(ReorderBuffer, ASilenceOnTheArrivalClockReleasesTheHeldMessagesAtTheNextArrivalAsTheTimerDoes)
{
  // 10 Hz, the derived window: two messages held. Nothing arrives for 1 s (more than a
  // window and five periods): the timer (releaseIfSilent) or the next arrival releases
  // them first, so that a message after the silence is judged against the same stream
  // live and in replay_bag.
  for (const bool timer : {false, true})
  {
    SCOPED_TRACE(timer ? "the timer" : "the next arrival");
    ReorderBuffer<int> buffer(-1.0, 1.0);
    std::vector<int> released;
    const auto keep = [&](double, int id) { released.push_back(id); };
    for (int k = 0; k < 20; ++k)
    {
      buffer.push(0.1 * k, 0.1 * k, k, keep);
      drainReady(buffer, released);
    }
    ASSERT_NEAR(buffer.silence(), 0.5, 1e-9);
    ASSERT_EQ(buffer.size(), 2u);
    buffer.releaseIfSilent(1.9 + 0.4, keep);  // not silent yet
    EXPECT_EQ(buffer.size(), 2u);
    if (timer)
      buffer.releaseIfSilent(1.9 + 1.0, keep);
    EXPECT_EQ(buffer.push(2.9, 1.9 + 1.0, 100, keep), ReorderVerdict::kHeld);
    EXPECT_EQ(released.size(), 20u);  // 18 by their stamps, the last 2 by the silence
    EXPECT_EQ(released.back(), 19);
  }
}
