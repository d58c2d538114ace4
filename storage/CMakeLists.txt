# moana::storage: the TrackStore interface and its SQLite implementation.
# Sees core types only (never gRPC or protobuf); the server joins them.
file(GLOB _storage_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER _storage_sources EXCLUDE REGEX "_(test|bench|main)\\.cc$")
add_library(moana_storage STATIC ${_storage_sources})
add_library(moana::storage ALIAS moana_storage)
target_include_directories(moana_storage PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(moana_storage
  PUBLIC moana::core absl::status absl::statusor absl::strings absl::time absl::span
         absl::synchronization absl::flat_hash_map absl::flat_hash_set
  PRIVATE SQLite::SQLite3 Threads::Threads)

# storage_bench: tests/bench/storage_bench.cc. tests/CMakeLists.txt makes a
# target of that name for every tests/bench/*_bench.cc (linking moana::core
# and benchmark); this adds moana::storage to it once that directory has been
# processed. Deferred, because tests/ is added after storage/.
if(MOANA_BUILD_BENCHMARKS AND MOANA_BUILD_TESTS)
  function(moana_storage_link_bench)
    if(TARGET storage_bench)
      target_link_libraries(storage_bench PRIVATE moana::storage)
    endif()
  endfunction()
  cmake_language(DEFER DIRECTORY ${PROJECT_SOURCE_DIR} CALL moana_storage_link_bench)
endif()
