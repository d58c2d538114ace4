// GoogleTest matchers for absl::Status and absl::StatusOr (Debian 12's Abseil
// ships none).
//
// Example:
//   EXPECT_THAT(ReadSeqInfo(path), IsOk());
//   EXPECT_THAT(ReadSeqInfo("/nope"), StatusIs(absl::StatusCode::kNotFound, HasSubstr("/nope")));
//   ASSERT_OK_AND_ASSIGN(SeqInfo info, ReadSeqInfo(path));
#ifndef MOANA_TESTS_TESTING_STATUS_MATCHERS_H_
#define MOANA_TESTS_TESTING_STATUS_MATCHERS_H_

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace moana::testing {

inline const absl::Status& GetStatus(const absl::Status& s) { return s; }
template <typename T>
const absl::Status& GetStatus(const absl::StatusOr<T>& s) {
  return s.status();
}

MATCHER(IsOk, "is OK") {
  const absl::Status& s = ::moana::testing::GetStatus(arg);
  if (!s.ok()) *result_listener << "status is " << s.ToString();
  return s.ok();
}

MATCHER_P2(StatusIs, code, message_matcher, "") {
  const absl::Status& s = ::moana::testing::GetStatus(arg);
  *result_listener << "status is " << s.ToString();
  return s.code() == code &&
         ::testing::ExplainMatchResult(message_matcher, std::string(s.message()),
                                       result_listener);
}

}  // namespace moana::testing

#define MOANA_TESTING_CONCAT_INNER_(a, b) a##b
#define MOANA_TESTING_CONCAT_(a, b) MOANA_TESTING_CONCAT_INNER_(a, b)
#define ASSERT_OK_AND_ASSIGN(lhs, rexpr)                                            \
  auto MOANA_TESTING_CONCAT_(statusor_, __LINE__) = (rexpr);                        \
  ASSERT_TRUE(MOANA_TESTING_CONCAT_(statusor_, __LINE__).ok())                      \
      << MOANA_TESTING_CONCAT_(statusor_, __LINE__).status().ToString();            \
  lhs = std::move(MOANA_TESTING_CONCAT_(statusor_, __LINE__)).value()
#define ASSERT_OK(expr) ASSERT_THAT((expr), ::moana::testing::IsOk())
#define EXPECT_OK(expr) EXPECT_THAT((expr), ::moana::testing::IsOk())

#endif  // MOANA_TESTS_TESTING_STATUS_MATCHERS_H_
