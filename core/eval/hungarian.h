// Minimum-cost rectangular assignment (the Hungarian method with shortest
// augmenting paths) on a dense row-major matrix of doubles: the evaluator's
// interface to core/common/assignment.h, which the tracker uses too.
//
// Example:
//   std::vector<int> col_of_row = eval::MinCostAssignment(cost, rows, cols);
//   // col_of_row[r] is the column given to row r, or -1.
#ifndef MOANA_CORE_EVAL_HUNGARIAN_H_
#define MOANA_CORE_EVAL_HUNGARIAN_H_

#include <vector>

namespace moana::core::eval {

// `cost` is row-major, rows x cols, finite. Assigns min(rows, cols) pairs so
// that every row (when rows <= cols) or every column (otherwise) is used
// exactly once and the sum of the chosen costs is minimal. Returns, per row,
// its column or -1 when the row is left out. Ties are broken
// deterministically, but not necessarily as scipy's linear_sum_assignment.
std::vector<int> MinCostAssignment(const std::vector<double>& cost, int rows, int cols);

}  // namespace moana::core::eval

#endif  // MOANA_CORE_EVAL_HUNGARIAN_H_
