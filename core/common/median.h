// The median of a sample, as every estimator here takes it: the element at
// rank n / 2 of the sorted values (the upper median for an even count), by
// std::nth_element on a copy; 0 for an empty sample.
#ifndef MOANA_CORE_COMMON_MEDIAN_H_
#define MOANA_CORE_COMMON_MEDIAN_H_

#include <algorithm>
#include <cstddef>
#include <vector>

namespace moana::common {

inline double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace moana::common

#endif  // MOANA_CORE_COMMON_MEDIAN_H_
