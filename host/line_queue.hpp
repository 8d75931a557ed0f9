// A bounded queue of G-code lines between the planning thread (producer) and the daemon's
// event loop (consumer): the planner blocks when it is `capacity` lines ahead, so a job of
// any length holds at most that many planned lines in memory.
#pragma once

#include <condition_variable>
#include <cstddef>
#include <deque>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

namespace trunnion::host {

class LineQueue {
 public:
  explicit LineQueue(std::size_t capacity) : capacity_(capacity ? capacity : 1) {}

  // Producer: blocks while full; false once cancelled (the producer should stop).
  bool push(std::string line) {
    std::unique_lock lock(mutex_);
    not_full_.wait(lock, [&] { return cancelled_ || lines_.size() < capacity_; });
    if (cancelled_) return false;
    lines_.push_back(std::move(line));
    return true;
  }
  // Producer: no more lines; `error` empty when the whole job was planned.
  void close(std::string error = {}) {
    std::lock_guard lock(mutex_);
    closed_ = true;
    error_ = std::move(error);
  }
  // Consumer: up to `max` lines without waiting.
  std::vector<std::string> take(std::size_t max) {
    std::vector<std::string> out;
    {
      std::lock_guard lock(mutex_);
      while (!lines_.empty() && out.size() < max) {
        out.push_back(std::move(lines_.front()));
        lines_.pop_front();
      }
    }
    not_full_.notify_all();
    return out;
  }
  // Consumer: stop the producer (its push returns false) and drop what is queued.
  void cancel() {
    {
      std::lock_guard lock(mutex_);
      cancelled_ = true;
      lines_.clear();
    }
    not_full_.notify_all();
  }
  bool cancelled() const {
    std::lock_guard lock(mutex_);
    return cancelled_;
  }
  // True once the producer closed and every line was taken.
  bool drained() const {
    std::lock_guard lock(mutex_);
    return closed_ && lines_.empty();
  }
  // True once the producer has finished (planned everything, or failed).
  bool closed() const {
    std::lock_guard lock(mutex_);
    return closed_;
  }
  std::optional<std::string> error() const {
    std::lock_guard lock(mutex_);
    if (!closed_ || error_.empty()) return std::nullopt;
    return error_;
  }
  std::size_t size() const {
    std::lock_guard lock(mutex_);
    return lines_.size();
  }
  std::size_t capacity() const { return capacity_; }

 private:
  mutable std::mutex mutex_;
  std::condition_variable not_full_;
  std::deque<std::string> lines_;
  std::size_t capacity_;
  bool closed_ = false;
  bool cancelled_ = false;
  std::string error_;
};

}  // namespace trunnion::host
