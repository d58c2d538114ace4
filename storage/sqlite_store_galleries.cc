// SqliteTrackStore::Impl: appearance galleries (PutGallery's write, which
// keeps the newest max_gallery_entries_per_track per track, and GetGallery).
#include "storage/sqlite_store_impl.h"

#include <vector>

#include "core/common/status_macros.h"

namespace moana::storage {

using internal::Connection;
using internal::Statement;
using internal::StatementResetter;

absl::Status SqliteTrackStore::Impl::ApplyGallery(int64_t key, const GalleryEntry& entry) {
  Connection& db = *writer_;
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      db.Cached("INSERT OR REPLACE INTO galleries(stream, track_id, updated_at_us, "
                "format_version, model) VALUES(?1, ?2, ?3, ?4, ?5)"));
  s->BindInt64(1, key);
  s->BindInt64(2, entry.track_id);
  s->BindInt64(3, entry.updated_at_us);
  s->BindInt64(4, entry.format_version);
  s->BindBlob(5, entry.model);
  MOANA_RETURN_IF_ERROR(s->Run());
  // Keep the newest max_gallery_entries_per_track entries of the track
  // (the primary key (stream, track_id, updated_at_us) serves both).
  MOANA_ASSIGN_OR_RETURN(
      Statement * trim,
      db.Cached("DELETE FROM galleries WHERE stream = ?1 AND track_id = ?2 AND "
                "updated_at_us < (SELECT updated_at_us FROM galleries WHERE stream = ?1 AND "
                "track_id = ?2 ORDER BY updated_at_us DESC LIMIT 1 OFFSET ?3)"));
  trim->BindInt64(1, key);
  trim->BindInt64(2, entry.track_id);
  trim->BindInt64(3, options_.max_gallery_entries_per_track - 1);
  return trim->Run();
}

absl::StatusOr<std::vector<GalleryEntry>> SqliteTrackStore::Impl::GetGallery(
    absl::string_view stream_id, int64_t track_id) {
  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  MOANA_ASSIGN_OR_RETURN(int64_t key, LookupKey(conn.get(), stream_id));
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      conn->Cached("SELECT track_id, updated_at_us, format_version, model FROM galleries "
                   "WHERE stream = ?1 AND track_id = ?2 ORDER BY updated_at_us"));
  StatementResetter reset(s);
  s->BindInt64(1, key);
  s->BindInt64(2, track_id);
  std::vector<GalleryEntry> entries;
  for (;;) {
    MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
    if (!row) break;
    GalleryEntry& e = entries.emplace_back();
    e.track_id = s->ColumnInt64(0);
    e.updated_at_us = s->ColumnInt64(1);
    e.format_version = static_cast<int32_t>(s->ColumnInt64(2));
    e.model = s->ColumnBlob(3);
  }
  return entries;
}

}  // namespace moana::storage
