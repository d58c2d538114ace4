# Placeholder until this folder's library is written: an empty target so the
# build and the test globs stay valid.
add_library(moana_server INTERFACE)
add_library(moana::server ALIAS moana_server)
