// planner/huge_pages.hpp: memory advised for huge pages behaves as ordinary memory.
#include "planner/huge_pages.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <vector>

namespace trunnion::planner {
namespace {

TEST(HugePages, AllocationsFromAHugePageUpAreWholeHugePages) {
  EXPECT_EQ(huge_page_rounded(0), 0u);
  EXPECT_EQ(huge_page_rounded(4096), 4096u);
  EXPECT_EQ(huge_page_rounded(kHugePageBytes - 1), kHugePageBytes - 1);
  EXPECT_EQ(huge_page_rounded(kHugePageBytes), kHugePageBytes);
  EXPECT_EQ(huge_page_rounded(kHugePageBytes + 1), 2 * kHugePageBytes);
  EXPECT_EQ(huge_page_rounded(5 * kHugePageBytes - 3), 5 * kHugePageBytes);
}

TEST(HugePages, LargeAllocationsAreAlignedToAHugePageAndHoldWhatIsWritten) {
  for (const std::size_t bytes : {std::size_t{100}, kHugePageBytes, 3 * kHugePageBytes + 17}) {
    auto* memory = static_cast<unsigned char*>(allocate_huge_page_backed(bytes));
    ASSERT_NE(memory, nullptr);
    if (bytes >= kHugePageBytes) {
      EXPECT_EQ(reinterpret_cast<std::uintptr_t>(memory) % kHugePageBytes, 0u) << bytes;
    }
    for (std::size_t i = 0; i < bytes; ++i) memory[i] = static_cast<unsigned char>(i * 7 + 3);
    bool same = true;
    for (std::size_t i = 0; i < bytes; ++i) {
      same = same && memory[i] == static_cast<unsigned char>(i * 7 + 3);
    }
    EXPECT_TRUE(same) << bytes;
    free_huge_page_backed(memory, bytes);
  }
}

TEST(HugePages, AVectorKeepsItsContentsAsItGrowsPastAHugePage) {
  std::vector<std::uint64_t, HugePageAllocator<std::uint64_t>> values;
  const std::size_t count = 3 * kHugePageBytes / sizeof(std::uint64_t) + 5;
  for (std::size_t i = 0; i < count; ++i) values.push_back(i * i);
  ASSERT_EQ(values.size(), count);
  std::size_t wrong = 0;
  for (std::size_t i = 0; i < count; ++i) wrong += values[i] == i * i ? 0 : 1;
  EXPECT_EQ(wrong, 0u);
  values.clear();
  values.shrink_to_fit();
  EXPECT_EQ(values.capacity(), 0u);
}

}  // namespace
}  // namespace trunnion::planner
