// A small command-line parser for the subcommands of the `moana` tool.
// Accepts `--name value`, `--name=value`, boolean `--flag`, and positionals.
// Every value is validated by the typed getters, which name the flag in the
// error.
//
// Example:
//   Args args;
//   MOANA_RETURN_IF_ERROR(args.Parse(argc, argv, /*boolean_flags=*/{"ground", "json"}));
//   MOANA_ASSIGN_OR_RETURN(double tau, args.GetDouble("tau-s", 0.30));
//   MOANA_RETURN_IF_ERROR(args.CheckAllUsed());
#ifndef MOANA_CORE_COMMON_ARGS_H_
#define MOANA_CORE_COMMON_ARGS_H_

#include <cstdint>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace moana::common {

class Args {
 public:
  // Parses argv[0..argc) (argv[0] is the first argument, not the program).
  // `boolean_flags` take no value. Errors: INVALID_ARGUMENT for a flag that
  // is given twice or lacks its value.
  absl::Status Parse(int argc, const char* const* argv,
                     const std::set<std::string>& boolean_flags = {});

  const std::vector<std::string>& positionals() const { return positionals_; }
  bool Has(const std::string& name) const;
  bool GetBool(const std::string& name);
  std::string GetString(const std::string& name, const std::string& default_value);
  absl::StatusOr<double> GetDouble(const std::string& name, double default_value);
  absl::StatusOr<int64_t> GetInt(const std::string& name, int64_t default_value);
  // INVALID_ARGUMENT naming the first flag that no getter asked for.
  absl::Status CheckAllUsed() const;

 private:
  std::map<std::string, std::string> values_;
  std::set<std::string> used_;
  std::vector<std::string> positionals_;
};

}  // namespace moana::common

#endif  // MOANA_CORE_COMMON_ARGS_H_
