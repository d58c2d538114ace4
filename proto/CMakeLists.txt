# Placeholder until this folder's library is written: an empty target so the
# build and the test globs stay valid.
add_library(moana_proto INTERFACE)
add_library(moana::proto ALIAS moana_proto)
