#include "storage/core_records.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace moana::storage {
namespace {

TEST(CoreRecordsTest, ConvertsEveryFieldOfAPoint) {
  core::TrackPoint p;
  p.track_id = 12;
  p.frame_index = 345;
  p.timestamp_s = 1700000000.1234565;
  p.box = {1, 2, 3, 4};
  p.ground_m = {5.5, -6.5};
  p.confidence = 0.75;
  p.interpolated = true;
  PointRecord r = ToPointRecord(p);
  EXPECT_EQ(r.track_id, 12);
  EXPECT_EQ(r.frame_index, 345);
  EXPECT_NEAR(static_cast<double>(r.timestamp_us), 1700000000123456.5, 1.0);
  EXPECT_EQ(r.box, p.box);
  EXPECT_EQ(r.ground_x_m, 5.5);
  EXPECT_EQ(r.ground_y_m, -6.5);
  EXPECT_EQ(r.confidence, 0.75);
  EXPECT_TRUE(r.interpolated);
  EXPECT_EQ(ToPointRecords({p, p}).size(), 2u);
}

TEST(CoreRecordsTest, MapsEventsToStates) {
  EXPECT_EQ(ToTrackState(core::TrackEventType::kConfirmed), TrackState::kActive);
  EXPECT_EQ(ToTrackState(core::TrackEventType::kReidentified), TrackState::kActive);
  EXPECT_EQ(ToTrackState(core::TrackEventType::kLost), TrackState::kLost);
  EXPECT_EQ(ToTrackState(core::TrackEventType::kDeleted), TrackState::kDeleted);
  EXPECT_EQ(ToMicros(1.5), 1500000);
  EXPECT_EQ(ToMicros(-0.0000015), -2);
}

}  // namespace
}  // namespace moana::storage
