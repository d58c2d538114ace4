# Placeholder until this folder's library is written: an empty target so the
# build and the test globs stay valid.
add_library(moana_storage INTERFACE)
add_library(moana::storage ALIAS moana_storage)
