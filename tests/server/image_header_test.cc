#include "server/image_header.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "opencv2/core.hpp"
#include "opencv2/imgcodecs.hpp"
#include "tests/testing/status_matchers.h"

namespace moana::server {
namespace {

using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

std::string Encode(const std::string& ext, int w, int h) {
  cv::Mat m(h, w, CV_8UC3, cv::Scalar(10, 80, 200));
  std::vector<uchar> buf;
  EXPECT_TRUE(cv::imencode(ext, m, buf));
  return std::string(buf.begin(), buf.end());
}

TEST(ImageHeaderTest, ReadsJpegAndPngSizesWithoutDecoding) {
  for (const std::string ext : {".jpg", ".png"}) {
    ASSERT_OK_AND_ASSIGN(ImageSize s, ReadImageSize(Encode(ext, 37, 21)));
    EXPECT_EQ(s.width, 37) << ext;
    EXPECT_EQ(s.height, 21) << ext;
    EXPECT_EQ(s.jpeg, ext == ".jpg");
  }
}

TEST(ImageHeaderTest, ReadsTheHugeSizeABombDeclares) {
  // A PNG header that declares 20000 x 20000: the size is read from 24 bytes.
  std::string png = Encode(".png", 4, 4);
  const unsigned char big[8] = {0, 0, 0x4e, 0x20, 0, 0, 0x4e, 0x20};  // 20000, 20000
  png.replace(16, 8, reinterpret_cast<const char*>(big), 8);
  ASSERT_OK_AND_ASSIGN(ImageSize s, ReadImageSize(png));
  EXPECT_EQ(s.width, 20000);
  EXPECT_EQ(s.height, 20000);
}

TEST(ImageHeaderTest, RefusesOtherFormatsAndCutHeadersNamingTheField) {
  EXPECT_THAT(ReadImageSize("GIF89a......"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("frame.image")));
  EXPECT_THAT(ReadImageSize(""), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("0 bytes")));
  const std::string jpg = Encode(".jpg", 16, 16);
  for (size_t cut : {2u, 3u, 10u, 20u}) {
    EXPECT_THAT(ReadImageSize(jpg.substr(0, cut)),
                StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("JPEG")))
        << cut;
  }
  EXPECT_THAT(ReadImageSize(Encode(".png", 8, 8).substr(0, 20)),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("cut short")));
}

TEST(ImageHeaderTest, NeverReadsPastTheBytesOnAnyTruncation) {
  // Every prefix of a real JPEG and PNG: an answer or an error, no crash
  // (run under the sanitizers by the fuzz script).
  for (const std::string ext : {".jpg", ".png"}) {
    const std::string bytes = Encode(ext, 33, 17);
    for (size_t n = 0; n <= bytes.size(); ++n) (void)ReadImageSize(bytes.substr(0, n));
  }
}

}  // namespace
}  // namespace moana::server
