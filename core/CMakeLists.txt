# The MOANA algorithm and its instruments. Depends on Eigen, OpenCV and Abseil
# only: never on gRPC, protobuf or SQLite (tests/core_deps_test.cmake checks).
add_subdirectory(common)
add_subdirectory(mot)
add_subdirectory(geometry)
add_subdirectory(appearance)
add_subdirectory(motion)
add_subdirectory(tracker)
add_subdirectory(eval)
add_subdirectory(synth)

# moana::core: everything a program needs to track.
add_library(moana_core INTERFACE)
target_link_libraries(moana_core INTERFACE moana::tracker moana::motion moana::appearance
                                           moana::geometry moana::mot moana::common)
add_library(moana::core ALIAS moana_core)

add_subdirectory(cli)
