// Files compiled into the binary (the viewer, the OpenAPI document), made by
// embed_files.cmake from server/http/web/ at build time.
#ifndef MOANA_SERVER_HTTP_EMBEDDED_FILES_H_
#define MOANA_SERVER_HTTP_EMBEDDED_FILES_H_

#include <cstddef>

#include "absl/types/span.h"

namespace moana::http {

struct EmbeddedFile {
  const char* path;          // URL path, e.g. "/index.html"
  const unsigned char* data;
  size_t size;
  const char* etag;          // quoted, from the content's SHA-256
  const char* content_type;
};

// Every embedded file, in the order they were listed.
absl::Span<const EmbeddedFile> EmbeddedFiles();

}  // namespace moana::http

#endif  // MOANA_SERVER_HTTP_EMBEDDED_FILES_H_
