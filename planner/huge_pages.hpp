// Memory for large arrays read at scattered places, backed by transparent huge pages where the
// kernel allows: the head check's occupancy blocks (planner/collision.hpp, several MB read a
// few cache lines at a time per query) took TLB misses on 4 kB pages. Debian's kernels
// default to THP "madvise", which gives huge pages only to memory that asks for them.
#pragma once

#include <cstddef>
#include <new>

namespace trunnion::planner {

inline constexpr std::size_t kHugePageBytes = std::size_t{2} << 20;

// What an allocation of `bytes` takes: below a huge page as asked, from one up rounded up to
// whole huge pages.
constexpr std::size_t huge_page_rounded(std::size_t bytes) {
  return bytes < kHugePageBytes ? bytes
                                : (bytes + kHugePageBytes - 1) / kHugePageBytes * kHugePageBytes;
}

// From a huge page up: aligned to one and advised (MADV_HUGEPAGE); below, ordinary memory.
// Throws std::bad_alloc. The advice is a hint: where the kernel refuses it (THP "never", no
// huge page free) the memory is ordinary pages, the same contents.
void* allocate_huge_page_backed(std::size_t bytes);
void free_huge_page_backed(void* memory, std::size_t bytes) noexcept;

// The same for a standard container.
template <class T>
struct HugePageAllocator {
  using value_type = T;
  HugePageAllocator() = default;
  template <class U>
  explicit HugePageAllocator(const HugePageAllocator<U>&) {}
  T* allocate(std::size_t n) {
    if (n > static_cast<std::size_t>(-1) / sizeof(T)) throw std::bad_array_new_length();
    return static_cast<T*>(allocate_huge_page_backed(n * sizeof(T)));
  }
  void deallocate(T* memory, std::size_t n) noexcept {
    free_huge_page_backed(memory, n * sizeof(T));
  }
  template <class U>
  bool operator==(const HugePageAllocator<U>&) const {
    return true;
  }
};

}  // namespace trunnion::planner
