// Range messages put back in stamp order before they reach the pipeline. Drivers deliver
// out of order (two publishers, a late one, a bag recorded from several machines); the
// pipeline refuses a message older than the last one it processed. The buffer holds each
// message until one stamped `window` later has arrived, and releases them oldest first; a
// message older than one already released is too late (the caller counts and drops it).
// Used the same way by the nodelet and replay_bag, so that both process the same stream.
#pragma once

#include <algorithm>
#include <cstddef>
#include <deque>
#include <limits>
#include <optional>
#include <utility>
#include <vector>

namespace uwb_novelty_ekf
{
/// What push() did with a message.
enum class ReorderVerdict
{
  kHeld,       ///< kept until its turn
  kTooLate,    ///< older than a message already released: not kept (count and drop it)
  kNewStream,  ///< older by more than the time jump: not kept; release the rest, restart(), push again
};

template <class Message>
class ReorderBuffer
{
public:
  /// Intervals of the input's rate the derived window is made of (its median, twice).
  static constexpr std::size_t kRateSamples = 32;
  static constexpr std::size_t kMinRateSamples = 8;

  /// `window` (s) >= 0: fixed; < 0: twice the median positive interval between consecutive
  /// arrivals' stamps over the last kRateSamples (0 until kMinRateSamples are known).
  /// `time_jump` (s): a message this much older than the last released one is a clock that
  /// jumped back (a looping bag, a restarted robot), as PipelineParams::time_jump_reset.
  ReorderBuffer(double window, double time_jump) : fixed_window_(window), time_jump_(time_jump) {}

  ReorderVerdict push(double stamp, Message message)
  {
    if (stamp < released_ - time_jump_)
      return ReorderVerdict::kNewStream;
    if (stamp < released_)
      return ReorderVerdict::kTooLate;
    learnRate(stamp);
    // After the messages of the same stamp: equal stamps keep their arrival order.
    const auto at = std::upper_bound(held_.begin(), held_.end(), stamp,
                                     [](double s, const Held& h) { return s < h.first; });
    held_.insert(at, Held(stamp, std::move(message)));
    newest_ = std::max(newest_, stamp);
    return ReorderVerdict::kHeld;
  }
  /// The oldest message once one at least `window()` newer has arrived.
  std::optional<std::pair<double, Message>> popReady()
  {
    if (held_.empty() || held_.front().first > newest_ - window())
      return std::nullopt;
    return popOldest();
  }
  /// The oldest message regardless (the end of a bag, a driver that fell silent).
  std::optional<std::pair<double, Message>> popOldest()
  {
    if (held_.empty())
      return std::nullopt;
    std::pair<double, Message> m = std::move(held_.front());
    held_.pop_front();
    released_ = m.first;
    return m;
  }
  const Message* oldest() const { return held_.empty() ? nullptr : &held_.front().second; }
  std::size_t size() const { return held_.size(); }
  /// s, the window in force.
  double window() const
  {
    if (fixed_window_ >= 0.0)
      return fixed_window_;
    if (intervals_.size() < kMinRateSamples)
      return 0.0;
    std::vector<double> sorted(intervals_.begin(), intervals_.end());
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2), sorted.end());
    return 2.0 * sorted[sorted.size() / 2];
  }
  /// Forgets the order (a clock that jumped back: the next message starts a new stream).
  void restart()
  {
    held_.clear();
    intervals_.clear();
    released_ = newest_ = last_arrival_ = -std::numeric_limits<double>::infinity();
  }

private:
  using Held = std::pair<double, Message>;

  void learnRate(double stamp)
  {
    if (fixed_window_ >= 0.0)
      return;
    const double interval = stamp - last_arrival_;
    last_arrival_ = stamp;
    if (!(interval > 0.0) || !(interval < std::numeric_limits<double>::infinity()))
      return;
    intervals_.push_back(interval);
    if (intervals_.size() > kRateSamples)
      intervals_.pop_front();
  }

  double fixed_window_, time_jump_;
  std::deque<Held> held_;  // by stamp
  std::deque<double> intervals_;
  double released_ = -std::numeric_limits<double>::infinity();
  double newest_ = -std::numeric_limits<double>::infinity();
  double last_arrival_ = -std::numeric_limits<double>::infinity();
};
}  // namespace uwb_novelty_ekf
