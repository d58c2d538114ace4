# moana::proto: the C++ (and gRPC) code generated from moana/v1/*.proto. The
# only library that compiles generated code; server and client link it.
file(GLOB _protos CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/moana/v1/*.proto)
add_library(moana_proto STATIC ${_protos})
target_link_libraries(moana_proto PUBLIC gRPC::grpc++ protobuf::libprotobuf)
# Generated headers are included as "moana/v1/tracker.grpc.pb.h".
target_include_directories(moana_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
get_target_property(_grpc_cpp_plugin gRPC::grpc_cpp_plugin LOCATION)
protobuf_generate(TARGET moana_proto LANGUAGE cpp
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET moana_proto LANGUAGE grpc
                  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
                  PLUGIN "protoc-gen-grpc=${_grpc_cpp_plugin}"
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
add_library(moana::proto ALIAS moana_proto)

# moana::proto_options: core::TrackerOptions <-> v1::TrackerOptions by the
# options table's field names (reflection). Here, next to the generated code,
# so that the client and the server share it without the client depending
# on the server.
add_library(moana_proto_options STATIC tracker_options_proto.cc)
target_include_directories(moana_proto_options PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(moana_proto_options PUBLIC moana::proto moana::tracker)
add_library(moana::proto_options ALIAS moana_proto_options)
