// The SQL schema of SqliteTrackStore and its migrations. Internal to storage/.
//
// Migration i (1-based) turns a version i-1 database into version i; it runs
// in one transaction together with `PRAGMA user_version = i`. A migration is
// never edited once released: a change of schema is a new migration.
#ifndef MOANA_STORAGE_SQLITE_SCHEMA_H_
#define MOANA_STORAGE_SQLITE_SCHEMA_H_

#include "absl/types/span.h"

namespace moana::storage::internal {

// kMigrations()[i] is the SQL of migration i + 1.
absl::Span<const char* const> Migrations();

}  // namespace moana::storage::internal

#endif  // MOANA_STORAGE_SQLITE_SCHEMA_H_
