#include "core/eval/hungarian.h"

#include "Eigen/Core"
#include "core/common/assignment.h"

namespace moana::core::eval {

std::vector<int> MinCostAssignment(const std::vector<double>& cost, int rows, int cols) {
  if (rows <= 0 || cols <= 0) return std::vector<int>(rows > 0 ? rows : 0, -1);
  const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>
      m(cost.data(), rows, cols);
  return SolveAssignment(m);
}

}  // namespace moana::core::eval
