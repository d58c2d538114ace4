// Minimum-cost assignment (the Hungarian algorithm, in its shortest
// augmenting path form with potentials, O(r^2 c)) for rectangular cost
// matrices with forbidden pairs. Used by the tracker (cross-matching, eq. 11;
// conflicts between free observations; re-identification) and by the
// evaluator (CLEAR MOT, Identity and HOTA matching).
//
//   Eigen::MatrixXd cost = ...;             // rows: targets, cols: observations
//   cost(0, 2) = kForbidden;                // this pair may never match
//   std::vector<int> match = SolveAssignment(cost);  // match[row] = col or -1
#ifndef MOANA_CORE_COMMON_ASSIGNMENT_H_
#define MOANA_CORE_COMMON_ASSIGNMENT_H_

#include <limits>
#include <vector>

#include "Eigen/Core"

namespace moana::core {

inline constexpr double kForbidden = std::numeric_limits<double>::infinity();

// Returns, for each row, the matched column or -1. The assignment matches as
// many pairs as possible among the allowed ones (finite cost) and, among
// those, minimises the total cost. Ties are broken deterministically (lowest
// indices first). Costs must be finite or kForbidden (NaN is treated as
// forbidden).
std::vector<int> SolveAssignment(const Eigen::MatrixXd& cost);

}  // namespace moana::core

#endif  // MOANA_CORE_COMMON_ASSIGNMENT_H_
