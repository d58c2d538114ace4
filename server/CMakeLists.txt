# moana::server: the gRPC tracking service (sessions, reactors, proto<->core
# conversion, status mapping, metrics, result sinks incl. the SQLite one, the
# query RPCs over moana::storage) and the moana-server tool.
file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER _sources EXCLUDE REGEX "_main\\.cc$")
add_subdirectory(http)

add_library(moana_server STATIC ${_sources})
target_include_directories(moana_server PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(moana_server PUBLIC moana::proto moana::proto_options moana::core moana::cli
                      moana::storage moana::http
                      opencv::imgcodecs
                      gRPC::grpc++ gRPC::grpc++_reflection Threads::Threads)
add_library(moana::server ALIAS moana_server)

add_executable(moana-server server_main.cc)
target_link_libraries(moana-server PRIVATE moana::server moana::version)

# The load benchmark (tests/bench/load/): N concurrent replays against an
# in-process server. Built here because it needs the server and the client.
if(MOANA_BUILD_BENCHMARKS AND EXISTS ${PROJECT_SOURCE_DIR}/tests/bench/load/load_bench.cc)
  add_executable(load_bench ${PROJECT_SOURCE_DIR}/tests/bench/load/load_bench.cc)
  target_link_libraries(load_bench PRIVATE moana::server moana::client moana::synth)
endif()

# The soak benchmark (tests/bench/soak/): N streams through a moana-server
# child process with --db for hours of stream time; memory, descriptors and
# database size sampled over the run (BENCHMARKS.md section 13).
if(MOANA_BUILD_BENCHMARKS AND EXISTS ${PROJECT_SOURCE_DIR}/tests/bench/soak/soak_bench.cc)
  add_executable(soak_bench ${PROJECT_SOURCE_DIR}/tests/bench/soak/soak_bench.cc)
  target_link_libraries(soak_bench PRIVATE moana::client moana::synth)
  target_compile_definitions(soak_bench PRIVATE MOANA_BINARY_DIR="${PROJECT_BINARY_DIR}")
  add_dependencies(soak_bench moana-server)
endif()
