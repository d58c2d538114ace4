// Test images: smooth random colour content, so that a box's features are
// textured but a few pixels' shift or noise keeps them close.
#ifndef MOANA_TESTS_TESTING_IMAGES_H_
#define MOANA_TESTS_TESTING_IMAGES_H_

#include <cstdint>

#include "opencv2/core.hpp"
#include "opencv2/imgproc.hpp"

namespace moana::testing {

// A `size` BGR image: a random `grid` (cols x rows) of colours, seeded,
// enlarged bicubically. A finer grid gives more texture per box.
inline cv::Mat SmoothRandomImage(uint64_t seed, cv::Size size, cv::Size grid) {
  cv::RNG rng(seed);
  cv::Mat small(grid, CV_8UC3);
  rng.fill(small, cv::RNG::UNIFORM, 0, 256);
  cv::Mat big;
  cv::resize(small, big, size, 0, 0, cv::INTER_CUBIC);
  return big;
}

}  // namespace moana::testing

#endif  // MOANA_TESTS_TESTING_IMAGES_H_
