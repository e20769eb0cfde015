#pragma once
// A counting malloc (malloc_counter.cpp interposes glibc's malloc, calloc, realloc, memalign,
// aligned_alloc and posix_memalign for the test executable). It sees operator new (which
// calls malloc) and also Eigen's heap allocations, which go to malloc directly, and KDL's.
//   rgc::test::MallocCounter count;  step(...);  EXPECT_EQ(count.allocations(), 0u);
#include <cstddef>

namespace rgc::test {

/// Number of malloc-family calls since program start (all threads).
std::size_t malloc_count() noexcept;

/// Counts malloc-family calls made between construction and `allocations()`.
class MallocCounter {
 public:
  MallocCounter() noexcept : start_(malloc_count()) {}
  std::size_t allocations() const noexcept { return malloc_count() - start_; }

 private:
  std::size_t start_;
};

}  // namespace rgc::test
