// Stream-id syntax and site checks (see access.h).
#include "server/access.h"

#include "absl/strings/str_cat.h"
#include "storage/quoted_input.h"

namespace moana::server {

absl::Status CheckStreamId(const std::string& id, absl::string_view field) {
  bool ok = !id.empty() && id.size() <= 128;
  for (char c : id) {
    ok = ok && ((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                c == '.' || c == '_' || c == ':' || c == '-');
  }
  if (ok) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(field, " ", storage::QuoteInput(id), ": must be 1 to 128 of [A-Za-z0-9._:-]"));
}

absl::Status CheckStreamSite(const std::string& stream_id, const std::string& stream_site,
                             const std::string& caller_site) {
  if (caller_site.empty() || caller_site == stream_site) return absl::OkStatus();
  return absl::PermissionDeniedError(
      absl::StrCat("stream_id ", storage::QuoteInput(stream_id), " belongs to another site"));
}

absl::StatusOr<std::string> ResolveOpenSite(const std::string& open_site,
                                            const std::string& caller_site,
                                            const std::string& server_site) {
  if (!caller_site.empty() && !open_site.empty() && open_site != caller_site) {
    return absl::PermissionDeniedError(absl::StrCat(
        "open.site ", storage::QuoteInput(open_site), ": the caller's token is for another site"));
  }
  // Without tokens the server serves its own site only.
  if (caller_site.empty() && !open_site.empty() && open_site != server_site) {
    return absl::PermissionDeniedError(absl::StrCat(
        "open.site ", storage::QuoteInput(open_site), ": this server serves site ",
        storage::QuoteInput(server_site), " (and has no tokens for others)"));
  }
  if (!open_site.empty()) return open_site;
  return !caller_site.empty() ? caller_site : server_site;
}

absl::Status UnknownStreamError(const std::string& stream_id) {
  return absl::NotFoundError(
      absl::StrCat("stream_id ", storage::QuoteInput(stream_id), ": unknown stream"));
}

}  // namespace moana::server
