#include "core/eval/hungarian.h"

#include <algorithm>
#include <limits>

namespace moana::core::eval {
namespace {

// Square-or-wide case: n <= m, a(i, j) for 1-based i, j.
template <typename Cost>
std::vector<int> SolveWide(int n, int m, const Cost& a) {
  const double kInf = std::numeric_limits<double>::infinity();
  std::vector<double> u(n + 1, 0.0), v(m + 1, 0.0), minv(m + 1);
  std::vector<int> p(m + 1, 0), way(m + 1, 0);
  std::vector<char> used(m + 1);
  for (int i = 1; i <= n; ++i) {
    p[0] = i;
    int j0 = 0;
    std::fill(minv.begin(), minv.end(), kInf);
    std::fill(used.begin(), used.end(), 0);
    do {
      used[j0] = 1;
      const int i0 = p[j0];
      double delta = kInf;
      int j1 = 0;
      for (int j = 1; j <= m; ++j) {
        if (used[j]) continue;
        const double cur = a(i0, j) - u[i0] - v[j];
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
  std::vector<int> col_of_row(n, -1);
  for (int j = 1; j <= m; ++j) {
    if (p[j] != 0) col_of_row[p[j] - 1] = j - 1;
  }
  return col_of_row;
}

}  // namespace

std::vector<int> MinCostAssignment(const std::vector<double>& cost, int rows, int cols) {
  if (rows <= 0 || cols <= 0) return std::vector<int>(rows > 0 ? rows : 0, -1);
  if (rows <= cols) {
    return SolveWide(rows, cols,
                     [&](int i, int j) { return cost[(i - 1) * cols + (j - 1)]; });
  }
  // Tall: solve the transpose, then invert the answer.
  const std::vector<int> row_of_col = SolveWide(
      cols, rows, [&](int i, int j) { return cost[(j - 1) * cols + (i - 1)]; });
  std::vector<int> col_of_row(rows, -1);
  for (int c = 0; c < cols; ++c) {
    if (row_of_col[c] >= 0) col_of_row[row_of_col[c]] = c;
  }
  return col_of_row;
}

}  // namespace moana::core::eval
