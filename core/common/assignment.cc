#include "core/common/assignment.h"

#include <algorithm>
#include <cmath>

namespace moana::core {
namespace {

// Square-or-wide (rows <= cols) solver on a dense finite matrix. Returns
// row -> col. Classic potentials formulation with 1-based sentinels.
std::vector<int> SolveDense(const Eigen::MatrixXd& a) {
  const int n = static_cast<int>(a.rows());
  const int m = static_cast<int>(a.cols());
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> u(n + 1, 0), v(m + 1, 0);
  std::vector<int> p(m + 1, 0), way(m + 1, 0);
  for (int i = 1; i <= n; ++i) {
    p[0] = i;
    int j0 = 0;
    std::vector<double> minv(m + 1, inf);
    std::vector<char> used(m + 1, 0);
    do {
      used[j0] = 1;
      const int i0 = p[j0];
      double delta = inf;
      int j1 = 0;
      for (int j = 1; j <= m; ++j) {
        if (used[j]) continue;
        const double cur = a(i0 - 1, j - 1) - u[i0] - v[j];
        if (cur < minv[j]) {
          minv[j] = cur;
          way[j] = j0;
        }
        if (minv[j] < delta) {
          delta = minv[j];
          j1 = j;
        }
      }
      for (int j = 0; j <= m; ++j) {
        if (used[j]) {
          u[p[j]] += delta;
          v[j] -= delta;
        } else {
          minv[j] -= delta;
        }
      }
      j0 = j1;
    } while (p[j0] != 0);
    do {
      const int j1 = way[j0];
      p[j0] = p[j1];
      j0 = j1;
    } while (j0 != 0);
  }
  std::vector<int> row_to_col(n, -1);
  for (int j = 1; j <= m; ++j) {
    if (p[j] != 0) row_to_col[p[j] - 1] = j - 1;
  }
  return row_to_col;
}

}  // namespace

std::vector<int> SolveAssignment(const Eigen::MatrixXd& cost) {
  const int rows = static_cast<int>(cost.rows());
  const int cols = static_cast<int>(cost.cols());
  std::vector<int> result(rows, -1);
  if (rows == 0 || cols == 0) return result;

  // Forbidden pairs get a cost larger than any sum of allowed costs, so the
  // solver first maximises the number of allowed matches, then minimises the
  // cost; forbidden matches are dropped afterwards.
  double max_abs = 0;
  bool any_allowed = false;
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      const double x = cost(r, c);
      if (std::isfinite(x)) {
        max_abs = std::max(max_abs, std::abs(x));
        any_allowed = true;
      }
    }
  }
  if (!any_allowed) return result;
  const double big = (max_abs + 1.0) * (std::min(rows, cols) + 1) * 2.0;

  const bool transpose = rows > cols;
  const int n = transpose ? cols : rows;
  const int m = transpose ? rows : cols;
  Eigen::MatrixXd a(n, m);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < m; ++j) {
      const double x = transpose ? cost(j, i) : cost(i, j);
      a(i, j) = std::isfinite(x) ? x : big;
    }
  }
  const std::vector<int> assign = SolveDense(a);
  for (int i = 0; i < n; ++i) {
    const int j = assign[i];
    if (j < 0) continue;
    const int r = transpose ? j : i;
    const int c = transpose ? i : j;
    if (std::isfinite(cost(r, c))) result[r] = c;
  }
  return result;
}

}  // namespace moana::core
