// A first-in first-out queue kept in one vector, for the planner's windows of moves.
#pragma once

#include <cstddef>
#include <utility>
#include <vector>

namespace trunnion::motion {

// Items are taken from the front by moving an index; the taken prefix is erased in bulk once
// it is three times as long as what is left, so an item is moved a third of a time on average
// (the vector grows to about four windows: a held move is 160 bytes). So the items in the
// queue are contiguous (a pass over the window is a loop over an array), and once the vector
// has grown, pushing allocates nothing: a deque allocates a block every few items and cannot
// be walked as an array.
template <class T>
class FrontQueue {
 public:
  std::size_t size() const { return items_.size() - front_; }
  bool empty() const { return size() == 0; }
  // The k-th item from the front.
  T& operator[](std::size_t k) { return items_[front_ + k]; }
  const T& operator[](std::size_t k) const { return items_[front_ + k]; }
  T& front() { return items_[front_]; }
  // The items as one array of size() elements, valid until the next push or pop.
  T* data() { return items_.data() + front_; }

  void push_back(T item) { items_.push_back(std::move(item)); }
  // Built in place: an item that is not cheap to copy (a held move) is written once.
  template <class... Args>
  void emplace_back(Args&&... args) {
    items_.emplace_back(std::forward<Args>(args)...);
  }
  void pop_front() {
    ++front_;
    if (front_ == items_.size()) {
      items_.clear();
      front_ = 0;
    } else if (front_ >= 3 * (items_.size() - front_)) {
      items_.erase(items_.begin(), items_.begin() + static_cast<std::ptrdiff_t>(front_));
      front_ = 0;
    }
  }

 private:
  std::vector<T> items_;
  std::size_t front_ = 0;
};

}  // namespace trunnion::motion
