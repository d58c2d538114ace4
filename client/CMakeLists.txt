# Placeholder until this folder's library is written: an empty target so the
# build and the test globs stay valid.
add_library(moana_client INTERFACE)
add_library(moana::client ALIAS moana_client)
