# MOANA tracking service: top-level build.
# One library target per folder, aliased moana::<name>. core/ never links gRPC,
# protobuf or SQLite; storage/ sees core types only; server/ joins them.
cmake_minimum_required(VERSION 3.25)
project(moana VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(MOANA_BUILD_TESTS "Build the unit and integration tests" ON)
option(MOANA_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
option(MOANA_WERROR "Treat warnings as errors" OFF)
# The libFuzzer binaries of tests/fuzz (clang only): every library is then
# compiled for coverage with AddressSanitizer and UBSan. Use a build folder of
# its own (tests/fuzz/README.md); the replay tests are built either way.
option(MOANA_FUZZ "Build the libFuzzer targets of tests/fuzz (clang)" OFF)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(MoanaDependencies)
include(MoanaModule)

# moana::version: the generated header <moana/version.h> (MOANA_VERSION, from
# project(VERSION) above), what every tool prints for --version.
configure_file(cmake/version.h.in ${PROJECT_BINARY_DIR}/generated/moana/version.h @ONLY)
add_library(moana_version INTERFACE)
target_include_directories(moana_version INTERFACE ${PROJECT_BINARY_DIR}/generated)
add_library(moana::version ALIAS moana_version)

add_compile_options(-Wall -Wextra -Wpedantic -Wno-unused-parameter)
if(MOANA_WERROR)
  add_compile_options(-Werror)
endif()
if(MOANA_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "MOANA_FUZZ needs clang (libFuzzer): configure with CXX=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

add_subdirectory(core)
add_subdirectory(storage)
add_subdirectory(proto)
add_subdirectory(server)
add_subdirectory(client)

if(MOANA_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

include(MoanaInstall)
