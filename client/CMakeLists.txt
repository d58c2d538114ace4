# moana::client: the client library of the tracking service and the
# moana-client tool (replay a sequence folder, list/describe/close streams).
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER _sources EXCLUDE REGEX "_main\\.cc$")
add_library(moana_client STATIC ${_sources})
target_include_directories(moana_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(moana_client PUBLIC moana::proto moana::proto_options moana::core moana::cli gRPC::grpc++)
add_library(moana::client ALIAS moana_client)

add_executable(moana-client client_main.cc)
target_link_libraries(moana-client PRIVATE moana::client moana::version)
