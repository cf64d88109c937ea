// Range messages put back in stamp order before they reach the pipeline. Drivers deliver
// out of order (two publishers, a late one, a bag recorded from several machines); the
// pipeline refuses a message older than the last one it processed. The buffer holds each
// message until one stamped `window` later has arrived, and releases them oldest first; a
// message older than one already released is too late (the caller counts and drops it).
// A message older by more than the time jump is either a stray (a driver replaying its
// buffer, a second publisher with a stale clock) or the first of a new stream (a looping
// bag, a restarted clock): the messages after it tell which, so it is kept aside until they
// do. Used the same way by the nodelet and replay_bag, so that both process the same stream.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <deque>
#include <limits>
#include <optional>
#include <utility>
#include <vector>

namespace uwb_novelty_ekf
{
/// Whether `stamp` is more than `time_jump` (s) behind `newest`: a jump back, or a stray.
/// The one test, so that the reorder buffer and the pipeline (RangeIntake) agree on every
/// stamp, to the last bit.
inline bool isFarBehind(double newest, double stamp, double time_jump) { return newest - stamp > time_jump; }

/// What push() did with a message.
enum class ReorderVerdict
{
  kHeld,       ///< kept until its turn
  kTooLate,    ///< older than a message already released: not kept (count and drop it)
  kBehind,     ///< older by more than the time jump: kept aside until the messages after it tell a
               ///< stray (dropped: takeStrays()) from a new stream
  kNewStream,  ///< with it the messages kept aside confirm a jump back: the old stream was released
               ///< (through push's `release`), the new one is held from its first message
};

template <class Message>
class ReorderBuffer
{
public:
  /// Intervals of the input's rate the derived window is made of (its median, twice).
  static constexpr std::size_t kRateSamples = 32;
  static constexpr std::size_t kMinRateSamples = 8;
  /// Messages, in a row and agreeing with each other, that confirm a jump back. One stray
  /// message or a driver's replayed epoch (one message per anchor, all of one stamp) is not
  /// a new stream; a looping bag or a restarted clock goes on, so waiting for a few of its
  /// messages costs only their latency (they are kept, and released once confirmed).
  static constexpr std::size_t kJumpConfirmations = 5;
  /// A new stream arrives about as fast as its stamps advance (a bag looped at up to 20x
  /// real time still does); a driver replaying its buffer sends seconds of stamps within
  /// milliseconds. Confirming messages must arrive over at least this share of their span.
  static constexpr double kMinArrivalShare = 0.05;
  /// The input is silent (the driver stopped, as at a bag's end) once nothing has arrived
  /// for a window and this many of its periods: then the held messages are released. A
  /// hiccup of a few periods is not silence; only the last messages before a real silence
  /// wait that long.
  static constexpr double kSilentPeriods = 5.0;
  /// At most this many messages kept aside (a memory bound: a stream that never confirms,
  /// e.g. a bag looped faster than kMinArrivalShare allows); the oldest go as strays.
  static constexpr std::size_t kMaxKeptAside = 10000;

  /// `window` (s) >= 0: fixed; < 0: twice medianInterval().
  /// `time_jump` (s): a message this much older than the last released one is a clock that
  /// jumped back (a looping bag, a restarted robot), as PipelineParams::time_jump_reset.
  ReorderBuffer(double window, double time_jump) : fixed_window_(window), time_jump_(time_jump) {}

  /// One message, arrived at `arrival` (s: wall time live, the record time in a bag).
  /// `release(stamp, message)` receives the old stream's held messages, oldest first, when
  /// this one confirms a jump back (kNewStream); nothing otherwise.
  template <class Release>
  ReorderVerdict push(double stamp, double arrival, Message message, Release&& release)
  {
    releaseIfSilent(arrival, release);  // what the input's silence released, before this message
    last_arrival_time_ = arrival;
    // Far behind, or too late but of the stream kept aside (a jump back by little more than
    // the time jump: its next messages are within it of the old stream).
    if (isFarBehind(released_, stamp, time_jump_) ||
        (stamp < released_ && !behind_.empty() && std::abs(stamp - behind_newest_) <= time_jump_))
      return keepBehind(stamp, arrival, std::move(message), release);
    if (stamp < released_)
      return ReorderVerdict::kTooLate;
    strays_ += behind_.size();  // the old stream goes on: what was kept aside were strays
    behind_.clear();
    hold(stamp, std::move(message));
    return ReorderVerdict::kHeld;
  }
  /// Messages kept aside (kBehind) that the stream did not confirm, dropped since the last
  /// call: the caller counts them as stale.
  std::size_t takeStrays() { return std::exchange(strays_, 0); }
  /// If nothing has arrived since `now` - silence() (the arrival clock: ROS time live, the
  /// record time in a bag), every held message, oldest first, to `release`; push() asks
  /// the same at each arrival, so that the nodelet's timer and replay_bag decide alike.
  template <class Release>
  void releaseIfSilent(double now, Release&& release)
  {
    if (!(now - last_arrival_time_ > silence()))
      return;
    while (auto m = popOldest())
      release(m->first, m->second);
  }
  /// s of arrival-clock time without a message after which the input is silent.
  double silence() const
  {
    double period = 0.0;
    if (!intervals_.empty())  // as soon as any is known, not only kMinRateSamples
    {
      std::vector<double> sorted(intervals_.begin(), intervals_.end());
      std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2), sorted.end());
      period = sorted[sorted.size() / 2];
    }
    return std::max(window(), kSilentPeriods * period);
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
  double window() const { return fixed_window_ >= 0.0 ? fixed_window_ : 2.0 * medianInterval(); }
  /// s, the median positive interval between consecutive arrivals' stamps over the last
  /// kRateSamples (0 until kMinRateSamples are known): the input's own period.
  double medianInterval() const
  {
    if (intervals_.size() < kMinRateSamples)
      return 0.0;
    std::vector<double> sorted(intervals_.begin(), intervals_.end());
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2), sorted.end());
    return sorted[sorted.size() / 2];
  }
  /// The end of the input (a bag's): every held message, oldest first; what is kept aside
  /// was never confirmed, so it counts as strays.
  template <class Release>
  void flush(Release&& release)
  {
    while (auto m = popOldest())
      release(m->first, m->second);
    strays_ += behind_.size();
    behind_.clear();
  }

private:
  using Held = std::pair<double, Message>;

  void hold(double stamp, Message message)
  {
    learnRate(stamp);
    // After the messages of the same stamp: equal stamps keep their arrival order.
    const auto at = std::upper_bound(held_.begin(), held_.end(), stamp,
                                     [](double s, const Held& h) { return s < h.first; });
    held_.insert(at, Held(stamp, std::move(message)));
    newest_ = std::max(newest_, stamp);
  }

  template <class Release>
  ReorderVerdict keepBehind(double stamp, double arrival, Message message, Release& release)
  {
    // Messages of one new stream agree: each within the time jump of the newest kept aside.
    if (!behind_.empty() && std::abs(stamp - behind_newest_) > time_jump_)
    {
      strays_ += behind_.size();
      behind_.clear();
    }
    if (behind_.empty())
    {
      behind_oldest_ = behind_newest_ = stamp;
      behind_first_arrival_ = arrival;
    }
    behind_newest_ = std::max(behind_newest_, stamp);
    behind_oldest_ = std::min(behind_oldest_, stamp);
    behind_.emplace_back(stamp, std::move(message));
    if (behind_.size() > kMaxKeptAside)
    {
      behind_.pop_front();
      ++strays_;
    }
    const double span = behind_newest_ - behind_oldest_;
    if (behind_.size() < kJumpConfirmations || !(span > 0.0) ||
        !(arrival - behind_first_arrival_ >= kMinArrivalShare * span))
      return ReorderVerdict::kBehind;
    while (auto m = popOldest())  // the old stream first; the pipeline then sees the jump back
      release(m->first, m->second);
    // The new stream keeps the input's learned rate (the same driver).
    held_.clear();
    released_ = newest_ = last_learned_stamp_ = -std::numeric_limits<double>::infinity();
    std::deque<Held> first = std::move(behind_);
    behind_.clear();
    for (Held& h : first)
      hold(h.first, std::move(h.second));
    return ReorderVerdict::kNewStream;
  }

  void learnRate(double stamp)
  {
    const double interval = stamp - last_learned_stamp_;
    last_learned_stamp_ = stamp;
    if (!(interval > 0.0) || !(interval < std::numeric_limits<double>::infinity()))
      return;
    intervals_.push_back(interval);
    if (intervals_.size() > kRateSamples)
      intervals_.pop_front();
  }

  double fixed_window_, time_jump_;
  std::deque<Held> held_;    // by stamp
  std::deque<Held> behind_;  // kept aside, in arrival order: a stray or a new stream
  double behind_oldest_ = 0.0, behind_newest_ = 0.0, behind_first_arrival_ = 0.0;
  std::size_t strays_ = 0;
  std::deque<double> intervals_;
  double released_ = -std::numeric_limits<double>::infinity();
  double newest_ = -std::numeric_limits<double>::infinity();
  double last_learned_stamp_ = -std::numeric_limits<double>::infinity();
  double last_arrival_time_ = std::numeric_limits<double>::infinity();  // none yet: never silent
};
}  // namespace uwb_novelty_ekf
