#include "core/tracker/row_height_model.h"

#include <gtest/gtest.h>

#include <random>

namespace moana::core {
namespace {

// Boxes of people on a flat ground: height = 0.5 x foot row - 40 (a horizon
// at row 80), with 3 % jitter, and every fifth box a false one of a third
// of the right height (a head-and-shoulders box).
RowHeightModel Taught(int n, unsigned seed = 7) {
  RowHeightModel m(1000, 50, 25);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> row(150, 470);
  std::normal_distribution<double> jitter(0, 0.03);
  for (int i = 0; i < n; ++i) {
    const double y = row(rng);
    const double h = (0.5 * y - 40) * (1 + jitter(rng));
    m.Add(y, i % 5 == 4 ? h / 3 : h);
  }
  return m;
}

TEST(RowHeightModelTest, NoAnswerBeforeEnoughSamples) {
  RowHeightModel m = Taught(49);
  EXPECT_FALSE(m.ready());
  EXPECT_FALSE(m.Expected(300).has_value());
  m.Add(300, 110);
  EXPECT_TRUE(m.Expected(300).has_value());
}

TEST(RowHeightModelTest, FitsTheHeightByRowThroughFalseBoxes) {
  const RowHeightModel m = Taught(600);
  ASSERT_TRUE(m.ready());
  EXPECT_NEAR(m.slope(), 0.5, 0.03);
  for (double y : {160.0, 300.0, 460.0}) {
    EXPECT_NEAR(*m.Expected(y) / (0.5 * y - 40), 1.0, 0.03) << "row " << y;
  }
}

TEST(RowHeightModelTest, RowsThatDoNotSpreadGiveOneScale) {
  // One person walking along one row: no slope can be seen.
  RowHeightModel m(1000, 50, 25);
  for (int i = 0; i < 200; ++i) m.Add(300 + (i % 3), 100 + (i % 7));
  ASSERT_TRUE(m.ready());
  EXPECT_EQ(m.slope(), 0);
  EXPECT_NEAR(*m.Expected(100), 103, 1.5);
  EXPECT_NEAR(*m.Expected(450), 103, 1.5);
}

TEST(RowHeightModelTest, AHeightThatShrinksDownTheImageGivesOneScale) {
  // No camera over a flat ground sees that: the median, not the line.
  RowHeightModel m(1000, 50, 25);
  for (int i = 0; i < 200; ++i) {
    const double y = 150 + i;
    m.Add(y, 300 - 0.5 * y);
  }
  ASSERT_TRUE(m.ready());
  EXPECT_EQ(m.slope(), 0);
  EXPECT_NEAR(*m.Expected(150), 300 - 0.5 * 250, 1.0);
}

TEST(RowHeightModelTest, NeverAnswersBelowAQuarterOfTheMedianHeight) {
  const RowHeightModel m = Taught(600);
  // Row 0 is above the horizon (row 80): the line gives a negative height.
  EXPECT_GT(*m.Expected(0), 0.2 * (0.5 * 310 - 40));
}

TEST(RowHeightModelTest, IgnoresBadSamples) {
  RowHeightModel m = Taught(100);
  const double before = *m.Expected(300);
  const size_t n = m.size();
  m.Add(300, 0);
  m.Add(300, -5);
  m.Add(300, std::numeric_limits<double>::quiet_NaN());
  m.Add(std::numeric_limits<double>::infinity(), 100);
  EXPECT_EQ(m.size(), n);
  EXPECT_EQ(*m.Expected(300), before);
}

TEST(RowHeightModelTest, ARestoredModelGoesOnExactlyAsTheOriginal) {
  RowHeightModel a = Taught(1234);  // past the window: the ring has wrapped
  RowHeightModel b(1000, 50, 25);
  b.Restore(a.SaveState());
  EXPECT_EQ(b.size(), a.size());
  EXPECT_EQ(*b.Expected(333), *a.Expected(333));
  for (int i = 0; i < 300; ++i) {
    const double y = 150 + (i * 37) % 320, h = 0.4 * y;
    a.Add(y, h);
    b.Add(y, h);
    ASSERT_EQ(*a.Expected(250), *b.Expected(250)) << "after " << i << " more samples";
  }
}

}  // namespace
}  // namespace moana::core
