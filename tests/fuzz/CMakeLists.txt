# Fuzz targets of every parser of outside input (tests/fuzz/<name>_fuzz.cc,
# each a plain LLVMFuzzerTestOneInput; see README.md here). Each is built:
#   - always, into <name>_fuzz_replay_test: a GoogleTest program that runs
#     the seeds of corpus/<name>/ and a few thousand inputs mutated from them
#     by a fixed-seed generator (fuzz_replay_test.cc), in ctest, with any
#     compiler;
#   - with MOANA_FUZZ=ON (clang only), into the libFuzzer binary
#     <name>_fuzzer, with AddressSanitizer and UBSan.

# moana_fuzz_target(<name> SOURCES <extra sources>... LIBS <libraries>...)
function(moana_fuzz_target name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  set(_src ${CMAKE_CURRENT_SOURCE_DIR}/${name}_fuzz.cc ${ARG_SOURCES})
  set(_suite "")
  string(REPLACE "_" ";" _words ${name})
  foreach(_w ${_words})
    string(SUBSTRING ${_w} 0 1 _first)
    string(TOUPPER ${_first} _first)
    string(SUBSTRING ${_w} 1 -1 _tail)
    string(APPEND _suite ${_first}${_tail})
  endforeach()
  set(_test ${name}_fuzz_replay_test)
  add_executable(${_test} ${_src} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_replay_test.cc)
  target_link_libraries(${_test} PRIVATE ${ARG_LIBS} GTest::gtest_main)
  target_include_directories(${_test} PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(${_test} PRIVATE
    MOANA_FUZZ_SUITE=${_suite}FuzzReplayTest
    MOANA_FUZZ_CORPUS_DIR="${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name}"
    MOANA_FUZZ_OUT_DIR="${CMAKE_CURRENT_BINARY_DIR}/out")
  gtest_discover_tests(${_test} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
  if(MOANA_FUZZ)
    add_executable(${name}_fuzzer ${_src})
    target_link_libraries(${name}_fuzzer PRIVATE ${ARG_LIBS})
    target_include_directories(${name}_fuzzer PRIVATE ${PROJECT_SOURCE_DIR})
    target_link_options(${name}_fuzzer PRIVATE -fsanitize=fuzzer)
  endif()
endfunction()

moana_fuzz_target(mot_io LIBS moana::core)
moana_fuzz_target(camera LIBS moana::core)
# The header check alone, not the whole server library (gRPC, protobuf).
moana_fuzz_target(image_header SOURCES ${PROJECT_SOURCE_DIR}/server/image_header.cc
                  LIBS absl::status absl::statusor absl::strings)
moana_fuzz_target(polygon LIBS moana::storage)
moana_fuzz_target(snapshot LIBS moana::core)
moana_fuzz_target(tracker_options LIBS moana::core)
moana_fuzz_target(store_query LIBS moana::storage)
moana_fuzz_target(http_api LIBS moana::http)
# A Track call's frames through the session (server/stream_session.h). The
# libFuzzer binary needs the whole server library built with clang.
moana_fuzz_target(track_request LIBS moana::server)
