#include "planner/huge_pages.hpp"

#include <sys/mman.h>

#include <cstdlib>

namespace trunnion::planner {

void* allocate_huge_page_backed(std::size_t bytes) {
  if (bytes < kHugePageBytes) return ::operator new(bytes);
  const std::size_t rounded = huge_page_rounded(bytes);
  void* memory = std::aligned_alloc(kHugePageBytes, rounded);
  if (memory == nullptr) throw std::bad_alloc();
  // A hint only: failure (THP compiled out or "never") leaves ordinary pages.
  (void)::madvise(memory, rounded, MADV_HUGEPAGE);
  return memory;
}

void free_huge_page_backed(void* memory, std::size_t bytes) noexcept {
  if (bytes < kHugePageBytes) {
    ::operator delete(memory);
  } else {
    std::free(memory);
  }
}

}  // namespace trunnion::planner
