# Finds the Debian 12 packages the project builds on and gives each one a
# target. OpenCV: Debian ships OpenCVConfig.cmake only with the full
# libopencv-dev (about 1.1 GB); we install the core/imgproc/imgcodecs subset
# (plus video and calib3d for camera-motion estimation) and make imported
# targets by hand.
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(absl CONFIG REQUIRED)
find_package(Threads REQUIRED)

find_path(MOANA_OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
foreach(_cv core imgproc imgcodecs video calib3d)
  find_library(MOANA_OPENCV_${_cv}_LIBRARY opencv_${_cv} REQUIRED)
  if(NOT TARGET opencv::${_cv})
    add_library(opencv::${_cv} SHARED IMPORTED)
    set_target_properties(opencv::${_cv} PROPERTIES
      IMPORTED_LOCATION "${MOANA_OPENCV_${_cv}_LIBRARY}"
      INTERFACE_INCLUDE_DIRECTORIES "${MOANA_OPENCV_INCLUDE_DIR}")
  endif()
endforeach()
set_property(TARGET opencv::imgproc APPEND PROPERTY INTERFACE_LINK_LIBRARIES opencv::core)
set_property(TARGET opencv::imgcodecs APPEND PROPERTY INTERFACE_LINK_LIBRARIES opencv::imgproc)
set_property(TARGET opencv::video APPEND PROPERTY INTERFACE_LINK_LIBRARIES opencv::imgproc)
set_property(TARGET opencv::calib3d APPEND PROPERTY INTERFACE_LINK_LIBRARIES opencv::imgproc)

find_package(SQLite3 REQUIRED)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)

if(MOANA_BUILD_TESTS)
  find_package(GTest CONFIG REQUIRED)
endif()
if(MOANA_BUILD_BENCHMARKS)
  find_package(benchmark CONFIG REQUIRED)
endif()

# The web API (server/http/): cpp-httplib is a shared library in Debian 12
# whose flags (OpenSSL, zlib, brotli defines) come from its pkg-config file;
# the header must be compiled with exactly those defines.
find_package(PkgConfig REQUIRED)
pkg_check_modules(CPP_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
find_package(nlohmann_json 3.10 CONFIG REQUIRED)
