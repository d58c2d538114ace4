// Access to a stream: the syntax of a stream id and the site checks that
// every RPC naming a stream applies (Track's open, DescribeStream,
// CloseStream, ListStreams and the stored-data queries), with one wording
// of their errors. Pure functions, no gRPC.
//
//   MOANA_RETURN_IF_ERROR(CheckStreamId(request.stream_id(), "stream_id"));
//   MOANA_RETURN_IF_ERROR(CheckStreamSite(id, stored.site, caller_site));
//
// `caller_site` is always the site of the caller's token, empty when the
// server has no tokens (then every stream of the server is the caller's).
#ifndef MOANA_SERVER_ACCESS_H_
#define MOANA_SERVER_ACCESS_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace moana::server {

// OK when `id` is a stream id, [A-Za-z0-9._:-]{1,128}; else INVALID_ARGUMENT
// naming `field` and quoting the id (truncated, storage::QuoteInput).
absl::Status CheckStreamId(const std::string& id, absl::string_view field);

// OK when the caller may touch the stream `stream_id` of `stream_site`;
// PERMISSION_DENIED "stream_id '...' belongs to another site" when not.
absl::Status CheckStreamSite(const std::string& stream_id, const std::string& stream_site,
                             const std::string& caller_site);

// The site a stream opened with OpenStream.site = `open_site` belongs to:
// `open_site` when set, else the caller's, else the server's own
// (`server_site`). PERMISSION_DENIED naming open.site when the caller's
// token is for another site, or, without tokens, when it is not the
// server's own.
absl::StatusOr<std::string> ResolveOpenSite(const std::string& open_site,
                                            const std::string& caller_site,
                                            const std::string& server_site);

// NOT_FOUND "stream_id '...': unknown stream": no session in memory and
// nothing open in the store.
absl::Status UnknownStreamError(const std::string& stream_id);

}  // namespace moana::server

#endif  // MOANA_SERVER_ACCESS_H_
