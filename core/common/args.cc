#include "core/common/args.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>

#include "absl/strings/str_cat.h"

namespace moana::common {

absl::Status Args::Parse(int argc, const char* const* argv,
                         const std::set<std::string>& boolean_flags) {
  for (int i = 0; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg.size() > 2 && arg.compare(0, 2, "--") == 0) {
      std::string name = arg.substr(2);
      std::string value;
      const size_t eq = name.find('=');
      if (eq != std::string::npos) {
        value = name.substr(eq + 1);
        name = name.substr(0, eq);
      } else if (boolean_flags.count(name) != 0) {
        value = "true";
      } else {
        if (i + 1 >= argc) {
          return absl::InvalidArgumentError(absl::StrCat("flag --", name, " needs a value"));
        }
        value = argv[++i];
      }
      if (values_.count(name) != 0) {
        return absl::InvalidArgumentError(absl::StrCat("flag --", name, " is given twice"));
      }
      values_[name] = value;
    } else if (arg == "-o") {
      if (i + 1 >= argc) return absl::InvalidArgumentError("flag -o needs a value");
      if (values_.count("output") != 0) {
        return absl::InvalidArgumentError("flag -o/--output is given twice");
      }
      values_["output"] = argv[++i];
    } else {
      positionals_.push_back(arg);
    }
  }
  return absl::OkStatus();
}

bool Args::Has(const std::string& name) const { return values_.count(name) != 0; }

bool Args::GetBool(const std::string& name) {
  used_.insert(name);
  auto it = values_.find(name);
  return it != values_.end() && it->second != "false" && it->second != "0";
}

std::string Args::GetString(const std::string& name, const std::string& default_value) {
  used_.insert(name);
  auto it = values_.find(name);
  return it == values_.end() ? default_value : it->second;
}

absl::StatusOr<double> Args::GetDouble(const std::string& name, double default_value) {
  used_.insert(name);
  auto it = values_.find(name);
  if (it == values_.end()) return default_value;
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(it->second.c_str(), &end);
  if (errno != 0 || end == it->second.c_str() || *end != '\0' || !std::isfinite(v)) {
    return absl::InvalidArgumentError(
        absl::StrCat("flag --", name, ": '", it->second, "' is not a finite number"));
  }
  return v;
}

absl::StatusOr<int64_t> Args::GetInt(const std::string& name, int64_t default_value) {
  used_.insert(name);
  auto it = values_.find(name);
  if (it == values_.end()) return default_value;
  errno = 0;
  char* end = nullptr;
  const long long v = std::strtoll(it->second.c_str(), &end, 10);
  if (errno != 0 || end == it->second.c_str() || *end != '\0') {
    return absl::InvalidArgumentError(
        absl::StrCat("flag --", name, ": '", it->second, "' is not an integer"));
  }
  return static_cast<int64_t>(v);
}

absl::Status Args::CheckAllUsed() const {
  for (const auto& [name, value] : values_) {
    if (used_.count(name) == 0) {
      return absl::InvalidArgumentError(absl::StrCat("unknown flag --", name));
    }
  }
  return absl::OkStatus();
}

}  // namespace moana::common
