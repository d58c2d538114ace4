// Status propagation helpers. Debian 12's Abseil (20220623) ships absl::Status
// and absl::StatusOr but no macros to propagate them; these are ours.
//
// Example:
//   absl::StatusOr<Sequence> LoadSequence(const std::string& dir) {
//     MOANA_ASSIGN_OR_RETURN(SeqInfo info, ReadSeqInfo(dir + "/seqinfo.ini"));
//     MOANA_RETURN_IF_ERROR(CheckImages(info));
//     return Sequence{info};
//   }
#ifndef MOANA_CORE_COMMON_STATUS_MACROS_H_
#define MOANA_CORE_COMMON_STATUS_MACROS_H_

#include "absl/status/status.h"
#include "absl/status/statusor.h"

// Evaluates `expr` (an absl::Status) and returns it from the enclosing
// function when it is not OK.
#define MOANA_RETURN_IF_ERROR(expr)                  \
  do {                                               \
    ::absl::Status moana_status_ = (expr);           \
    if (!moana_status_.ok()) return moana_status_;   \
  } while (0)

#define MOANA_STATUS_CONCAT_INNER_(a, b) a##b
#define MOANA_STATUS_CONCAT_(a, b) MOANA_STATUS_CONCAT_INNER_(a, b)

// Evaluates `rexpr` (an absl::StatusOr<T>); on error returns its status from
// the enclosing function, else moves the value into `lhs` (a declaration or
// an assignable expression).
#define MOANA_ASSIGN_OR_RETURN(lhs, rexpr) \
  MOANA_ASSIGN_OR_RETURN_IMPL_(MOANA_STATUS_CONCAT_(moana_statusor_, __LINE__), lhs, rexpr)

#define MOANA_ASSIGN_OR_RETURN_IMPL_(statusor, lhs, rexpr) \
  auto statusor = (rexpr);                                 \
  if (!statusor.ok()) return statusor.status();            \
  lhs = std::move(statusor).value()

#endif  // MOANA_CORE_COMMON_STATUS_MACROS_H_
