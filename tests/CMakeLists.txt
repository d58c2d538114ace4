# One test program per tests/<area>/*_test.cc, discovered by CTest.
include(GoogleTest)

set(MOANA_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH
    "MOTChallenge sequences for the real-data tests (skipped when absent)")

# moana_add_test(<file> <libraries>...): one gtest program, its compile
# definitions, and its tests discovered by CTest.
function(moana_add_test file)
  get_filename_component(name ${file} NAME_WE)
  add_executable(${name} ${file})
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gmock_main)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
  target_compile_definitions(${name} PRIVATE
    MOANA_DATA_DIR="${MOANA_DATA_DIR}"
    MOANA_TEST_TMPDIR="${CMAKE_CURRENT_BINARY_DIR}/tmp"
    MOANA_BINARY_DIR="${PROJECT_BINARY_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

# Each core test links what its area needs: the tracker core always, the
# instruments (moana::eval, moana::synth) and the offline tool's library
# (moana::cli: the track and calibrate commands) only where the test is
# about them, named here.
set(_core_tests_of_eval eval_test mot_io_test calibration_metrics_test)
set(_core_tests_of_synth synth_test)
set(_core_tests_of_the_tool golden_test golden_digest_test track_command_test
    calibrate_command_test)
file(GLOB _core_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/core/*_test.cc)
foreach(_file ${_core_tests})
  get_filename_component(_name ${_file} NAME_WE)
  set(_libs moana::core opencv::imgcodecs)
  if(_name IN_LIST _core_tests_of_eval)
    list(APPEND _libs moana::eval moana::cli)
  elseif(_name IN_LIST _core_tests_of_synth)
    list(APPEND _libs moana::synth)
  elseif(_name IN_LIST _core_tests_of_the_tool)
    list(APPEND _libs moana::eval moana::cli moana::synth)
  endif()
  moana_add_test(${_file} ${_libs})
endforeach()

# Storage and service tests: tests/storage/*_test.cc, tests/server/*_test.cc.
file(GLOB _storage_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/storage/*_test.cc)
foreach(_file ${_storage_tests})
  moana_add_test(${_file} moana::storage moana::core)
endforeach()
file(GLOB _server_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/server/*_test.cc)
foreach(_file ${_server_tests})
  moana_add_test(${_file} moana::server moana::client moana::cli moana::synth moana::core)
  get_filename_component(_name ${_file} NAME_WE)
  if(_name MATCHES "^http_")
    # The web API's tests talk HTTP with cpp-httplib's client and read JSON.
    target_link_libraries(${_name} PRIVATE moana::http PkgConfig::CPP_HTTPLIB
                          nlohmann_json::nlohmann_json)
  endif()
  if(TARGET moana-server)
    add_dependencies(${_name} moana-server moana-client)  # some tests run the real binaries
  endif()
endforeach()

# Fuzz targets and their deterministic replay tests (tests/fuzz/README.md).
add_subdirectory(fuzz)

# Operating a site (tests/deploy/*_test.sh, each given the build and source
# dirs): the online backup of a database while the real server writes to it,
# a real Prometheus scraping a real server, the shipped alerting rules.
if(TARGET moana-server)
  file(GLOB _deploy_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/deploy/*_test.sh)
  foreach(_file ${_deploy_tests})
    get_filename_component(_name ${_file} NAME_WE)
    add_test(NAME ${_name} COMMAND bash ${_file} ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
    # 77: a tool the test needs is not installed (the test says which).
    set_tests_properties(${_name} PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)
  endforeach()
endif()

# core/ must not see gRPC, protobuf or SQLite.
add_test(NAME CoreDependsOnNoServiceLibraries
         COMMAND ${CMAKE_COMMAND} -DCORE_DIR=${PROJECT_SOURCE_DIR}/core
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/core_deps_test.cmake)

if(MOANA_BUILD_BENCHMARKS)
  file(GLOB _benches CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/*_bench.cc)
  foreach(_file ${_benches})
    get_filename_component(_name ${_file} NAME_WE)
    add_executable(${_name} ${_file})
    target_link_libraries(${_name} PRIVATE moana::cli moana::core moana::eval moana::synth
                          opencv::imgcodecs benchmark::benchmark)
    target_include_directories(${_name} PRIVATE ${PROJECT_SOURCE_DIR})
    target_compile_definitions(${_name} PRIVATE MOANA_DATA_DIR="${MOANA_DATA_DIR}")
  endforeach()
  # storage_bench also times the web API's `tracks` (server/http/) and the v2 -> v3
  # migration (it makes a version-2 file with sqlite3 itself).
  if(TARGET storage_bench AND TARGET moana_http)
    target_link_libraries(storage_bench PRIVATE moana::http SQLite::SQLite3)
  endif()
endif()
