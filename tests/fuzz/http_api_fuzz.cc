// Fuzz target: the web store's HTTP/JSON API (server/http/api.h) on decoded
// requests: the routes' path captures and every query parameter (times,
// sizes, bbox, shapes, page tokens), against a small in-memory store.
//
// Input: line 1 is the path (without the query string); each further line
// is one "name=value" parameter.
#include <cstdint>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"
#include "server/http/api.h"
#include "tests/fuzz/fuzz_store.h"
#include "tests/fuzz/fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const moana::http::Api* const api = [] {
    moana::http::ApiOptions options;
    options.site = "lab";
    options.max_wait_s = 0;  // a long-poll returns at once
    return new moana::http::Api(options, &moana::fuzz::FuzzStore(), nullptr, nullptr);
  }();
  const std::string text(reinterpret_cast<const char*>(data), size);
  moana::http::ApiRequest request;
  bool first = true;
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    if (first) {
      request.path = std::string(line);
      first = false;
      continue;
    }
    const size_t eq = line.find('=');
    if (eq == absl::string_view::npos) continue;
    request.params.emplace(std::string(line.substr(0, eq)), std::string(line.substr(eq + 1)));
  }
  moana::http::ApiResponse response = api->Handle(request);
  moana::fuzz::Check(response.status != 500,
                     absl::StrCat("500 for ", request.path, ": ", response.body));
  moana::fuzz::Check(response.status >= 200 && response.status < 600,
                     absl::StrCat("HTTP status ", response.status));
  if (response.stream) {
    std::string chunk;
    for (int i = 0; i < 64 && response.stream(&chunk); ++i) chunk.clear();
  }
  if (response.on_done) response.on_done();
  return 0;
}
