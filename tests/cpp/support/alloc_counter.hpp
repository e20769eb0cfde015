#pragma once
// A counting global operator new for proving that hot paths allocate nothing (STYLE.md).
// Link tests/cpp/support/alloc_counter.cpp (every test executable does) and wrap the code under
// test in an AllocationCounter scope:
//   rgc::test::AllocationCounter count;  step(...);  EXPECT_EQ(count.allocations(), 0);
#include <atomic>
#include <cstddef>

namespace rgc::test {

/// Number of calls to operator new / new[] since program start (all threads).
std::size_t allocation_count() noexcept;

/// Counts allocations made between construction and `allocations()`.
class AllocationCounter {
 public:
  AllocationCounter() noexcept : start_(allocation_count()) {}
  std::size_t allocations() const noexcept { return allocation_count() - start_; }

 private:
  std::size_t start_;
};

}  // namespace rgc::test
