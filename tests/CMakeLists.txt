# One test program per tests/<area>/*_test.cc, discovered by CTest.
include(GoogleTest)

set(MOANA_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH
    "MOTChallenge sequences for the real-data tests (skipped when absent)")

file(GLOB _core_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/core/*_test.cc)
foreach(_file ${_core_tests})
  get_filename_component(_name ${_file} NAME_WE)
  add_executable(${_name} ${_file})
  # Each test links what its area needs: the tracker core always, the
  # instruments and the offline tool only where the test is about them.
  set(_libs moana::core opencv::imgcodecs GTest::gmock_main)
  if(_name MATCHES "^(eval|mot_io|golden|cli|track_command)")
    list(APPEND _libs moana::eval moana::cli)
  endif()
  if(_name MATCHES "^(synth|golden|cli|track_command)")
    list(APPEND _libs moana::synth)
  endif()
  target_link_libraries(${_name} PRIVATE ${_libs})
  target_include_directories(${_name} PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(${_name} PRIVATE
    MOANA_DATA_DIR="${MOANA_DATA_DIR}"
    MOANA_TEST_TMPDIR="${CMAKE_CURRENT_BINARY_DIR}/tmp"
    MOANA_BINARY_DIR="${PROJECT_BINARY_DIR}")
  gtest_discover_tests(${_name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endforeach()

# Storage and service tests: tests/storage/*_test.cc, tests/server/*_test.cc.
foreach(_area storage server)
  file(GLOB _area_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${_area}/*_test.cc)
  foreach(_file ${_area_tests})
    get_filename_component(_name ${_file} NAME_WE)
    add_executable(${_name} ${_file})
    if(_area STREQUAL "storage")
      target_link_libraries(${_name} PRIVATE moana::storage moana::core GTest::gmock_main)
    else()
      target_link_libraries(${_name} PRIVATE moana::server moana::client moana::cli moana::synth
                            moana::core GTest::gmock_main)
    endif()
    target_include_directories(${_name} PRIVATE ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
    if(_area STREQUAL "server" AND TARGET moana-server)
      add_dependencies(${_name} moana-server)  # some tests run the real binary
    endif()
    target_compile_definitions(${_name} PRIVATE
      MOANA_DATA_DIR="${MOANA_DATA_DIR}"
      MOANA_TEST_TMPDIR="${CMAKE_CURRENT_BINARY_DIR}/tmp"
      MOANA_BINARY_DIR="${PROJECT_BINARY_DIR}")
    gtest_discover_tests(${_name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
  endforeach()
endforeach()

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
endif()
