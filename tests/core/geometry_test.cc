// Tests of core/geometry: camera models, file formats, ground homography fit
// and box measurement. Real-data tests skip when MOANA_DATA_DIR is absent.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "Eigen/Dense"
#include "Eigen/Geometry"
#include "core/common/random.h"
#include "core/geometry/camera.h"
#include "core/geometry/ground_homography.h"
#include "core/geometry/towncentre_camera.h"
#include "core/geometry/tsai_camera.h"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;
using Matrix34d = Eigen::Matrix<double, 3, 4>;

// --- helpers ---------------------------------------------------------------

std::string TmpPath(const std::string& name) {
  std::filesystem::create_directories(MOANA_TEST_TMPDIR);
  return std::string(MOANA_TEST_TMPDIR) + "/geometry_test_" + name;
}

std::string WriteTmp(const std::string& name, const std::string& text) {
  const std::string path = TmpPath(name);
  std::ofstream(path) << text;
  return path;
}

std::string DataDir() { return MOANA_DATA_DIR; }
bool HasData(const std::string& rel) { return std::filesystem::exists(DataDir() + "/" + rel); }

struct CsvRow {
  int frame, id;
  Box box;
  double conf, x, y;
};

// The MOT CSV, parsed here so these tests do not depend on core/mot.
std::vector<CsvRow> ReadCsv(const std::string& path) {
  std::vector<CsvRow> rows;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    CsvRow r;
    if (std::sscanf(line.c_str(), "%d,%d,%lf,%lf,%lf,%lf,%lf,%lf,%lf", &r.frame, &r.id, &r.box.left,
                    &r.box.top, &r.box.width, &r.box.height, &r.conf, &r.x, &r.y) == 9) {
      rows.push_back(r);
    }
  }
  return rows;
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : v[v.size() / 2];
}
double Percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : v[static_cast<size_t>(q * (v.size() - 1))];
}

// A pinhole camera at `centre` looking at `target` (Z up), f in pixels.
Matrix34d LookAt(double f, double cx, double cy, const Eigen::Vector3d& centre,
                 const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - centre).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d(0, 0, 1)).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d r;
  r.row(0) = x.transpose();
  r.row(1) = y.transpose();
  r.row(2) = z.transpose();
  Eigen::Matrix3d k;
  k << f, 0, cx, 0, f, cy, 0, 0, 1;
  Matrix34d rt;
  rt.leftCols<3>() = r;
  rt.col(3) = -r * centre;
  return k * rt;
}

Matrix34d SyntheticP() {
  return LookAt(800, 320, 240, Eigen::Vector3d(-2, -8, 6), Eigen::Vector3d(3, 10, 0));
}

// --- projection camera -------------------------------------------------------

TEST(ProjectionCameraTest, ProjectsBackProjectsAndFindsCentre) {
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(SyntheticP(), 640, 480));
  EXPECT_NEAR((cam->Center() - Eigen::Vector3d(-2, -8, 6)).norm(), 0, 1e-9);
  const auto target = cam->Project(Eigen::Vector3d(3, 10, 0));
  ASSERT_TRUE(target.has_value());
  EXPECT_NEAR(target->x(), 320, 1e-9);
  EXPECT_NEAR(target->y(), 240, 1e-9);
  for (const Eigen::Vector3d& w : {Eigen::Vector3d(1, 5, 0), Eigen::Vector3d(-3, 20, 0.9),
                                  Eigen::Vector3d(4, 2, 1.7)}) {
    const auto px = cam->Project(w);
    ASSERT_TRUE(px.has_value());
    const auto back = cam->BackProjectToPlane(*px, w.z());
    ASSERT_TRUE(back.has_value());
    EXPECT_NEAR((*back - w).norm(), 0, 1e-9);
  }
  EXPECT_EQ(cam->image_width(), 640);
  EXPECT_EQ(cam->image_height(), 480);
}

TEST(ProjectionCameraTest, BehindCameraAndAboveHorizonGiveNullopt) {
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(SyntheticP(), 640, 480));
  EXPECT_FALSE(cam->Project(Eigen::Vector3d(-7, -26, 0)).has_value());  // behind
  // A row far above the image centre looks at the sky.
  EXPECT_FALSE(cam->BackProjectToPlane(Eigen::Vector2d(320, -2000), 0).has_value());
  // The plane above the camera is not seen looking down.
  EXPECT_FALSE(cam->BackProjectToPlane(Eigen::Vector2d(320, 400), 10).has_value());
}

TEST(ProjectionCameraTest, SignAndScaleOfMatrixDoNotMatter) {
  ASSERT_OK_AND_ASSIGN(auto a, MakeProjectionCamera(SyntheticP(), 640, 480));
  ASSERT_OK_AND_ASSIGN(auto b, MakeProjectionCamera(-3.5 * SyntheticP(), 640, 480));
  const Eigen::Vector3d w(2, 7, 0.5);
  ASSERT_TRUE(b->Project(w).has_value());
  EXPECT_NEAR((*a->Project(w) - *b->Project(w)).norm(), 0, 1e-9);
  EXPECT_FALSE(b->Project(Eigen::Vector3d(-7, -26, 0)).has_value());
}

TEST(ProjectionCameraTest, RejectsSingularMatrix) {
  Matrix34d p = SyntheticP();
  p.col(2) = p.col(0);
  EXPECT_THAT(MakeProjectionCamera(p, 640, 480),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("singular")));
}

TEST(MoanaFormatTest, SerializeParseRoundTripIsExact) {
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(SyntheticP(), 640, 480));
  const std::string text = cam->Serialize();
  EXPECT_THAT(text, ::testing::StartsWith("moana-camera v1\nimage_size 640 480\nprojection\n"));
  ASSERT_OK_AND_ASSIGN(auto parsed, ParseCamera(text, "mem"));
  EXPECT_EQ(parsed->Serialize(), text);
  EXPECT_EQ(parsed->image_width(), 640);
  const Eigen::Vector3d w(1, 9, 1);
  EXPECT_NEAR((*parsed->Project(w) - *cam->Project(w)).norm(), 0, 1e-6);
}

TEST(MoanaFormatTest, AcceptsCommentsAndLoadsFromFile) {
  const std::string text =
      "# a camera\nmoana-camera v1\n# size\nimage_size 100 50\nprojection\n"
      "100 0 50 0  # row 0\n0 100 25 0\n0 0 1 0\n";
  ASSERT_OK_AND_ASSIGN(auto cam, LoadCamera(WriteTmp("comments.cam", text)));
  // P(2,2) > 0 is flipped: this camera looks along +Z (up), so (0, 0, 10) is
  // behind it after the sign convention.
  EXPECT_EQ(cam->image_width(), 100);
  EXPECT_NEAR(cam->Center().norm(), 0, 1e-12);
  EXPECT_FALSE(cam->Project(Eigen::Vector3d(0, 0, 10)).has_value());
  EXPECT_TRUE(cam->Project(Eigen::Vector3d(0, 0, -10)).has_value());
}

TEST(MoanaFormatTest, MalformedTextNamesSourceAndField) {
  EXPECT_THAT(ParseCamera("", "a.cam"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("a.cam")));
  EXPECT_THAT(ParseCamera("moana-camera v2\n", "a.cam"),
              StatusIs(absl::StatusCode::kInvalidArgument, AllOf(HasSubstr("a.cam:1"),
                                                                 HasSubstr("moana-camera v1"))));
  EXPECT_THAT(ParseCamera("moana-camera v1\nprojection\n", "a.cam"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("image_size")));
  EXPECT_THAT(ParseCamera("moana-camera v1\nimage_size 10 10\nprojection\n1 2 3 4\n5 6 x 8\n",
                          "a.cam"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("a.cam:5"), HasSubstr("'x'"), HasSubstr("projection"))));
  EXPECT_THAT(ParseCamera("moana-camera v1\nimage_size 10 10\nprojection\n1 2 3 4\n5 6 7 8\n",
                          "a.cam"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("'projection' needs 12 numbers, got 8"))));
  EXPECT_THAT(ParseCamera("moana-camera v1\nimage_size 10 10\nfisheye\n", "a.cam"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("a.cam:3"), HasSubstr("fisheye"))));
  EXPECT_THAT(ParseCamera("moana-camera v1\nimage_size 10 10\ntsai\ngeometry 1 2 3 4 5 6\n", "t.cam"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("t.cam"), HasSubstr("intrinsic"))));
  EXPECT_THAT(ParseCamera("moana-camera v1\nimage_size 10 nan\nprojection\n", "a.cam"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("a.cam:2")));
}

TEST(LoadCameraTest, MissingFileAndUnknownFormat) {
  EXPECT_THAT(LoadCamera("/nonexistent/cam.xml"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("/nonexistent/cam.xml")));
  const std::string path = WriteTmp("unknown.txt", "hello world\n");
  EXPECT_THAT(LoadCamera(path), StatusIs(absl::StatusCode::kInvalidArgument,
                                         AllOf(HasSubstr(path), HasSubstr("unknown camera format"))));
}

// --- Tsai ---------------------------------------------------------------------

// Made-up parameters in the PETS 2009 layout (not the real calibration).
std::string SyntheticTsaiXml(const std::string& extrinsic_extra = "",
                             const std::string& focal = "6.0") {
  return "<?xml version=\"1.0\"?>\n<Camera name=\"Synthetic\">\n"
         "  <Geometry width=\"720\" height=\"576\" ncx=\"760\" nfx=\"720\" dx=\"5e-3\" "
         "dy=\"5e-3\" dpx=\"5.2777777e-3\" dpy=\"5e-3\"/>\n"
         "  <Intrinsic focal=\"" + focal + "\" kappa1=\"4e-3\" cx=\"350\" cy=\"290\" sx=\"1.05\"/>\n"
         "  <Extrinsic tx=\"500\" ty=\"-2000\" tz=\"30000\" rx=\"2.1\" ry=\"-0.8\" rz=\"-0.4\"" +
         extrinsic_extra + "/>\n</Camera>\n";
}

TEST(TsaiCameraTest, ParsesXmlAndRoundTripsWithDistortion) {
  ASSERT_OK_AND_ASSIGN(TsaiParameters p, ParsePetsTsaiXml(SyntheticTsaiXml(), "syn.xml"));
  EXPECT_EQ(p.width, 720);
  EXPECT_DOUBLE_EQ(p.kappa1, 4e-3);
  EXPECT_DOUBLE_EQ(p.rz, -0.4);
  ASSERT_OK_AND_ASSIGN(auto cam, MakeTsaiCamera(p, PetsMotToTsaiMm(), "tsai syn"));
  // Pixels all over the image back-project to the ground and project back.
  int seen = 0;
  for (double u = 20; u < 720; u += 70) {
    for (double v = 20; v < 576; v += 55) {
      const auto w = cam->BackProjectToPlane(Eigen::Vector2d(u, v), 0.0);
      if (!w) continue;
      ++seen;
      EXPECT_NEAR(w->z(), 0, 1e-9);
      const auto px = cam->Project(*w);
      ASSERT_TRUE(px.has_value());
      EXPECT_NEAR((*px - Eigen::Vector2d(u, v)).norm(), 0, 1e-6) << u << "," << v;
    }
  }
  EXPECT_GT(seen, 20);
  // The centre is where every back-projected ray starts: its projection is
  // undefined, and points along a ray map to one pixel.
  const auto w0 = cam->BackProjectToPlane(Eigen::Vector2d(300, 400), 0.0);
  const auto w1 = cam->BackProjectToPlane(Eigen::Vector2d(300, 400), 1.0);
  ASSERT_TRUE(w0 && w1);
  const Eigen::Vector3d c = cam->Center();
  EXPECT_NEAR(((*w0 - c).normalized() - (*w1 - c).normalized()).norm(), 0, 1e-9);
}

TEST(TsaiCameraTest, DistortionMatchesTsaiDefinition) {
  ASSERT_OK_AND_ASSIGN(TsaiParameters p, ParsePetsTsaiXml(SyntheticTsaiXml(), "syn.xml"));
  ASSERT_OK_AND_ASSIGN(auto cam, MakeTsaiCamera(p, PetsMotToTsaiMm(), "tsai syn"));
  const Eigen::Vector3d w(3.0, -4.0, 0.0);
  const auto px = cam->Project(w);
  ASSERT_TRUE(px.has_value());
  // Independent check: distorted sensor coordinates from the pixel satisfy
  // Xu = Xd (1 + kappa1 rd^2) with Xu the perspective image of w.
  const Eigen::Vector3d c = TsaiRotation(p.rx, p.ry, p.rz) * (1000 * w) +
                            Eigen::Vector3d(p.tx, p.ty, p.tz);
  const double xu = p.focal * c.x() / c.z(), yu = p.focal * c.y() / c.z();
  const double xd = (px->x() - p.cx) * p.dpx / p.sx, yd = (px->y() - p.cy) * p.dpy;
  const double k = 1 + p.kappa1 * (xd * xd + yd * yd);
  EXPECT_NEAR(xd * k, xu, 1e-9);
  EXPECT_NEAR(yd * k, yu, 1e-9);
  EXPECT_GT(std::abs(k - 1), 1e-3);  // distortion is not negligible here
}

TEST(TsaiCameraTest, SerializeParseRoundTrip) {
  ASSERT_OK_AND_ASSIGN(TsaiParameters p, ParsePetsTsaiXml(SyntheticTsaiXml(), "syn.xml"));
  ASSERT_OK_AND_ASSIGN(auto cam, MakeTsaiCamera(p, PetsMotToTsaiMm(), "tsai syn"));
  const std::string text = cam->Serialize();
  ASSERT_OK_AND_ASSIGN(auto back, ParseCamera(text, "syn.cam"));
  EXPECT_EQ(back->Serialize(), text);
  const Eigen::Vector3d w(1, -2, 1.5);
  EXPECT_NEAR((*back->Project(w) - *cam->Project(w)).norm(), 0, 1e-6);
}

TEST(TsaiCameraTest, MalformedXmlNamesFileElementAndAttribute) {
  std::string xml = SyntheticTsaiXml();
  const std::string no_kappa = xml.replace(xml.find("kappa1="), 7, "kappaX=");
  const std::string path = WriteTmp("no_kappa.xml", no_kappa);
  EXPECT_THAT(LoadCamera(path), StatusIs(absl::StatusCode::kInvalidArgument,
                                         AllOf(HasSubstr(path), HasSubstr("<Intrinsic>"),
                                               HasSubstr("kappa1"))));
  EXPECT_THAT(ParsePetsTsaiXml(SyntheticTsaiXml("", "six"), "f.xml"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("f.xml"), HasSubstr("focal"), HasSubstr("six"))));
  std::string no_ext = SyntheticTsaiXml();
  no_ext.replace(no_ext.find("<Extrinsic"), 10, "<Extrinsix");
  EXPECT_THAT(ParsePetsTsaiXml(no_ext, "g.xml"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("<Extrinsic>")));
  ASSERT_OK_AND_ASSIGN(TsaiParameters p, ParsePetsTsaiXml(SyntheticTsaiXml("", "0"), "z.xml"));
  EXPECT_THAT(MakeTsaiCamera(p, PetsMotToTsaiMm(), "z.xml"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("focal")));
}

class PetsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!HasData("PETS09-S2L1/calib/View_001.xml") || !HasData("PETS09-S2L1/gt/gt.txt")) {
      GTEST_SKIP() << "PETS09-S2L1 not found under MOANA_DATA_DIR=" << DataDir();
    }
  }
};

TEST_F(PetsTest, GroundTruthWorldPointsProjectToFootPixels) {
  ASSERT_OK_AND_ASSIGN(auto cam, LoadCamera(DataDir() + "/PETS09-S2L1/calib/View_001.xml"));
  EXPECT_EQ(cam->image_width(), 768);
  EXPECT_THAT(cam->Describe(), HasSubstr("View_001.xml"));
  const auto gt = ReadCsv(DataDir() + "/PETS09-S2L1/gt/gt.txt");
  ASSERT_GT(gt.size(), 4000u);
  std::vector<double> px_err, m_err;
  for (const auto& r : gt) {
    const Eigen::Vector2d foot(r.box.foot_x(), r.box.foot_y());
    const auto px = cam->Project(Eigen::Vector3d(r.x, r.y, 0));
    ASSERT_TRUE(px.has_value());
    px_err.push_back((*px - foot).norm());
    const auto w = cam->BackProjectToPlane(*px, 0);
    ASSERT_TRUE(w.has_value());
    EXPECT_NEAR((w->head<2>() - Eigen::Vector2d(r.x, r.y)).norm(), 0, 1e-6);
    const auto wf = cam->BackProjectToPlane(foot, 0);
    ASSERT_TRUE(wf.has_value());
    m_err.push_back((wf->head<2>() - Eigen::Vector2d(r.x, r.y)).norm());
  }
  std::printf("PETS Tsai: gt world -> foot pixel error median %.2f px, p90 %.2f px (%zu rows); "
              "foot pixel -> world error median %.3f m, p90 %.3f m\n",
              Median(px_err), Percentile(px_err, 0.9), px_err.size(), Median(m_err),
              Percentile(m_err, 0.9));
  EXPECT_LT(Median(px_err), 4.0);
  EXPECT_LT(Percentile(px_err, 0.9), 8.0);
  EXPECT_LT(Median(m_err), 0.15);
  const Eigen::Vector3d c = cam->Center();
  EXPECT_GT(c.z(), 3.0);  // camera well above the ground, Z up
  EXPECT_LT(c.z(), 20.0);
}

TEST_F(PetsTest, MeasuredHeightsArePlausible) {
  ASSERT_OK_AND_ASSIGN(auto cam, LoadCamera(DataDir() + "/PETS09-S2L1/calib/View_001.xml"));
  const auto gt = ReadCsv(DataDir() + "/PETS09-S2L1/gt/gt.txt");
  std::vector<double> heights, widths;
  for (const auto& r : gt) {
    auto g = MeasureBox(*cam, r.box);
    ASSERT_THAT(g, IsOk());
    heights.push_back(g->height_m);
    widths.push_back(g->width_m);
    EXPECT_NEAR((Eigen::Vector3d(g->foot_m.x(), g->foot_m.y(), 0) - cam->Center()).norm(),
                g->depth_m, 1e-9);
  }
  std::printf("PETS Tsai MeasureBox on gt: median height %.2f m, median width %.2f m\n",
              Median(heights), Median(widths));
  EXPECT_GT(Median(heights), 1.5);
  EXPECT_LT(Median(heights), 1.95);
  EXPECT_GT(Median(widths), 0.3);
  EXPECT_LT(Median(widths), 1.0);
}

TEST_F(PetsTest, SerializedTsaiCameraReloads) {
  ASSERT_OK_AND_ASSIGN(auto cam, LoadCamera(DataDir() + "/PETS09-S2L1/calib/View_001.xml"));
  const std::string path = WriteTmp("pets.cam", cam->Serialize());
  ASSERT_OK_AND_ASSIGN(auto back, LoadCamera(path));
  const Eigen::Vector3d w(-5, -8, 0);
  EXPECT_NEAR((*back->Project(w) - *cam->Project(w)).norm(), 0, 1e-5);
}

// --- TownCentre .ci -------------------------------------------------------------

std::string SyntheticCi(const Eigen::Quaterniond& q, const std::string& k1 = "-0.2") {
  std::ostringstream s;
  s.precision(17);
  s << "FocalLengthX: 1500\nFocalLengthY: 1510\nPrincipalPointX: 960\nPrincipalPointY: 540\n"
    << "Skew: 0\nTranslationX: 0.5\nTranslationY: 2.0\nTranslationZ: 15\n"
    << "RotationX: " << q.x() << "\nRotationY: " << q.y() << "\nRotationZ: " << q.z()
    << "\nRotationW: " << q.w() << "\nDistortionK1: " << k1
    << "\nDistortionK2: 0.05\nDistortionP1: 0.001\nDistortionP2: -0.002\n";
  return s.str();
}

Eigen::Quaterniond SyntheticCiRotation() {
  // Camera looking down at 30 degrees: world -> camera.
  return Eigen::Quaterniond(Eigen::AngleAxisd(-(M_PI / 2 + M_PI / 6), Eigen::Vector3d::UnitX()));
}

TEST(TownCentreCameraTest, ProjectsLikeOpenCvModelAndRoundTrips) {
  const Eigen::Quaterniond q = SyntheticCiRotation();
  ASSERT_OK_AND_ASSIGN(auto cam, LoadCamera(WriteTmp("town.ci", SyntheticCi(q))));
  EXPECT_THAT(cam->Describe(), HasSubstr("towncentre"));
  const Eigen::Vector3d w(1.0, 10.0, 0.0);
  const Eigen::Vector3d c = q.toRotationMatrix() * w + Eigen::Vector3d(0.5, 2.0, 15);
  ASSERT_GT(c.z(), 0);
  const double x = c.x() / c.z(), y = c.y() / c.z(), r2 = x * x + y * y;
  const double radial = 1 - 0.2 * r2 + 0.05 * r2 * r2;
  const double xd = x * radial + 2 * 0.001 * x * y - 0.002 * (r2 + 2 * x * x);
  const double yd = y * radial + 0.001 * (r2 + 2 * y * y) + 2 * -0.002 * x * y;
  const auto px = cam->Project(w);
  ASSERT_TRUE(px.has_value());
  EXPECT_NEAR(px->x(), 1500 * xd + 960, 1e-9);
  EXPECT_NEAR(px->y(), 1510 * yd + 540, 1e-9);
  const auto back = cam->BackProjectToPlane(*px, 0);
  ASSERT_TRUE(back.has_value());
  EXPECT_NEAR((*back - w).norm(), 0, 1e-6);
  EXPECT_GT(cam->Center().z(), 0);
  ASSERT_OK_AND_ASSIGN(auto reparsed, ParseCamera(cam->Serialize(), "town.cam"));
  EXPECT_NEAR((*reparsed->Project(w) - *px).norm(), 0, 1e-5);
}

TEST(TownCentreCameraTest, MalformedFilesNameFileAndKey) {
  std::string text = SyntheticCi(SyntheticCiRotation());
  const std::string no_k2 = text.substr(0, text.find("DistortionK2")) +
                            text.substr(text.find("DistortionP1"));
  const std::string p1 = WriteTmp("no_k2.ci", no_k2);
  EXPECT_THAT(LoadCamera(p1), StatusIs(absl::StatusCode::kInvalidArgument,
                                       AllOf(HasSubstr(p1), HasSubstr("DistortionK2"))));
  const std::string p2 = WriteTmp("bad_k1.ci", SyntheticCi(SyntheticCiRotation(), "abc"));
  EXPECT_THAT(LoadCamera(p2), StatusIs(absl::StatusCode::kInvalidArgument,
                                       AllOf(HasSubstr(p2), HasSubstr("DistortionK1"),
                                             HasSubstr("abc"))));
}

// --- ground homography ----------------------------------------------------------

struct GroundData {
  std::vector<Eigen::Vector2d> px, world;
};

GroundData MakeGroundData(const Camera& cam, int n, double outlier_fraction, uint64_t seed) {
  common::Rng rng(seed);
  GroundData d;
  while (static_cast<int>(d.px.size()) < n) {
    const Eigen::Vector3d w(-8 + 22 * rng.Uniform(), 2 + 25 * rng.Uniform(), 0);
    const auto px = cam.Project(w);
    if (!px || px->x() < 0 || px->x() >= 640 || px->y() < 0 || px->y() >= 480) continue;
    d.px.push_back(*px);
    d.world.push_back(w.head<2>());
  }
  for (int i = 0; i < static_cast<int>(outlier_fraction * n); ++i) {
    d.world[i] += Eigen::Vector2d(4 + 10 * rng.Uniform(), -6 + 12 * rng.Uniform());
  }
  return d;
}

TEST(GroundFitTest, RecoversSyntheticCameraExactly) {
  ASSERT_OK_AND_ASSIGN(auto truth, MakeProjectionCamera(SyntheticP(), 640, 480));
  const GroundData d = MakeGroundData(*truth, 60, 0.0, 7);
  ASSERT_OK_AND_ASSIGN(GroundCameraFit fit, FitGroundCamera(d.px, d.world, 640, 480, {}));
  EXPECT_EQ(fit.homography.num_inliers, 60);
  EXPECT_LT(fit.homography.median_residual_m, 1e-6);
  EXPECT_NEAR(fit.focal_px, 800, 1e-3);
  EXPECT_FALSE(fit.left_handed_world);
  EXPECT_NEAR((fit.camera->Center() - Eigen::Vector3d(-2, -8, 6)).norm(), 0, 1e-5);
  for (const Eigen::Vector3d& w : {Eigen::Vector3d(0, 5, 0), Eigen::Vector3d(2, 12, 1.8)}) {
    EXPECT_NEAR((*fit.camera->Project(w) - *truth->Project(w)).norm(), 0, 1e-4);
  }
}

TEST(GroundFitTest, RobustToTwentyPercentOutliers) {
  ASSERT_OK_AND_ASSIGN(auto truth, MakeProjectionCamera(SyntheticP(), 640, 480));
  GroundData d = MakeGroundData(*truth, 200, 0.2, 11);
  // Small noise on the inliers too.
  common::Rng rng(3);
  for (size_t i = 40; i < d.px.size(); ++i) {
    d.px[i] += Eigen::Vector2d(rng.Uniform() - 0.5, rng.Uniform() - 0.5);
  }
  ASSERT_OK_AND_ASSIGN(GroundCameraFit fit, FitGroundCamera(d.px, d.world, 640, 480, {}));
  for (int i = 0; i < 40; ++i) EXPECT_FALSE(fit.homography.inliers[i]) << i;
  EXPECT_GE(fit.homography.num_inliers, 155);
  EXPECT_NEAR(fit.focal_px, 800, 40);
  EXPECT_NEAR(fit.camera_height_m, 6, 0.3);
  const Eigen::Vector3d w(1, 8, 0);
  EXPECT_LT((*fit.camera->Project(w) - *truth->Project(w)).norm(), 1.5);
  // FitCameraFromGroundPoints is the same fit.
  ASSERT_OK_AND_ASSIGN(auto cam, FitCameraFromGroundPoints(d.px, d.world, 640, 480));
  EXPECT_NEAR((*cam->Project(w) - *fit.camera->Project(w)).norm(), 0, 1e-9);
}

TEST(GroundFitTest, LeftHandedWorldStillPutsCameraAbove) {
  ASSERT_OK_AND_ASSIGN(auto truth, MakeProjectionCamera(SyntheticP(), 640, 480));
  GroundData d = MakeGroundData(*truth, 50, 0.0, 5);
  for (auto& w : d.world) w = Eigen::Vector2d(w.y(), w.x());  // swap X and Y
  ASSERT_OK_AND_ASSIGN(GroundCameraFit fit, FitGroundCamera(d.px, d.world, 640, 480, {}));
  EXPECT_TRUE(fit.left_handed_world);
  EXPECT_NEAR(fit.camera_height_m, 6, 1e-5);
  const auto px = fit.camera->Project(Eigen::Vector3d(8, 1, 1.7));  // swapped (1, 8, 1.7)
  ASSERT_TRUE(px.has_value());
  EXPECT_NEAR((*px - *truth->Project(Eigen::Vector3d(1, 8, 1.7))).norm(), 0, 1e-4);
}

TEST(GroundFitTest, RejectsTooFewOrDegeneratePoints) {
  std::vector<Eigen::Vector2d> px(5, Eigen::Vector2d(1, 2)), world(5, Eigen::Vector2d(0, 0));
  EXPECT_THAT(FitCameraFromGroundPoints(px, world, 640, 480),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr(">= 8")));
  std::vector<Eigen::Vector2d> line_px, line_w;
  for (int i = 0; i < 20; ++i) {
    line_px.emplace_back(10 * i, 5 * i);
    line_w.emplace_back(i, 2 * i);
  }
  EXPECT_THAT(FitCameraFromGroundPoints(line_px, line_w, 640, 480),
              StatusIs(absl::StatusCode::kInvalidArgument, ::testing::_));
}

TEST(TudTest, GroundFitFromDetectionWorldColumns) {
  if (!HasData("TUD-Stadtmitte/det/det.txt")) {
    GTEST_SKIP() << "TUD-Stadtmitte not found under MOANA_DATA_DIR=" << DataDir();
  }
  const auto det = ReadCsv(DataDir() + "/TUD-Stadtmitte/det/det.txt");
  std::vector<Eigen::Vector2d> px, world;
  for (const auto& r : det) {
    px.emplace_back(r.box.foot_x(), r.box.foot_y());
    world.emplace_back(r.x, r.y);
  }
  ASSERT_OK_AND_ASSIGN(GroundCameraFit fit, FitGroundCamera(px, world, 640, 480, {}));
  std::vector<double> heights, widths;
  for (const auto& r : det) {
    auto g = MeasureBox(*fit.camera, r.box);
    if (g.ok()) heights.push_back(g->height_m), widths.push_back(g->width_m);
  }
  std::vector<double> reproj;
  for (size_t i = 0; i < px.size(); ++i) {
    if (!fit.homography.inliers[i]) continue;
    auto w = fit.camera->BackProjectToPlane(px[i], 0);
    ASSERT_TRUE(w.has_value());
    reproj.push_back((w->head<2>() - world[i]).norm());
  }
  std::printf("TUD ground fit: %d/%zu inliers, homography median residual %.4f m, camera "
              "median residual %.4f m (%.2f px), f = %.1f px, camera height %.2f m, left-handed %d; "
              "MeasureBox median height %.2f m, width %.2f m\n",
              fit.homography.num_inliers, px.size(), fit.homography.median_residual_m,
              Median(reproj), fit.median_reprojection_px, fit.focal_px, fit.camera_height_m, fit.left_handed_world,
              Median(heights), Median(widths));
  const Eigen::Vector3d c = fit.camera->Center();
  std::printf("TUD camera centre (%.2f, %.2f, %.2f)\n", c.x(), c.y(), c.z());
  EXPECT_GT(fit.homography.num_inliers, static_cast<int>(0.9 * px.size()));
  EXPECT_LT(fit.homography.median_residual_m, 0.05);
  EXPECT_LT(Median(reproj), 0.05);
  EXPECT_GT(Median(heights), 1.5);
  EXPECT_LT(Median(heights), 1.9);
}

// --- MeasureBox ---------------------------------------------------------------------

TEST(MeasureBoxTest, RecoversPoleHeightWidthAndDepth) {
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(SyntheticP(), 640, 480));
  const Eigen::Vector3d foot(2, 9, 0);
  const auto f = cam->Project(foot);
  const auto h = cam->Project(foot + Eigen::Vector3d(0, 0, 1.8));
  ASSERT_TRUE(f && h);
  // Lateral width of 0.6 m across the line of sight.
  const Eigen::Vector2d sight = (foot - cam->Center()).head<2>().normalized();
  const Eigen::Vector3d lat(-sight.y() * 0.3, sight.x() * 0.3, 0);
  const double w_px = (*cam->Project(foot + lat) - *cam->Project(foot - lat)).norm();
  Box box{f->x() - 0.5 * w_px, h->y(), w_px, f->y() - h->y()};
  ASSERT_OK_AND_ASSIGN(BoxGeometry g, MeasureBox(*cam, box));
  EXPECT_NEAR((g.foot_m - foot.head<2>()).norm(), 0, 1e-6);
  EXPECT_NEAR(g.height_m, 1.8, 0.01);  // head column differs slightly: pole leans in the image
  EXPECT_NEAR(g.width_m, 0.6, 0.01);
  EXPECT_NEAR(g.depth_m, (foot - cam->Center()).norm(), 1e-9);
}

TEST(MeasureBoxTest, RejectsDegenerateAndAboveHorizonBoxes) {
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(SyntheticP(), 640, 480));
  EXPECT_THAT(MeasureBox(*cam, Box{10, 10, 0, 20}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("degenerate")));
  EXPECT_THAT(MeasureBox(*cam, Box{300, -3000, 40, 100}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("horizon")));
}

// --- MeasureBoxCovariance --------------------------------------------------------

// The box of a 1.7 m x 0.5 m person standing at ground point `foot`.
Box PersonBoxAt(const Camera& cam, const Eigen::Vector3d& foot) {
  const Eigen::Vector2d f = *cam.Project(foot);
  const Eigen::Vector2d h = *cam.Project(foot + Eigen::Vector3d(0, 0, 1.7));
  const Eigen::Vector2d sight = (foot - cam.Center()).head<2>().normalized();
  const Eigen::Vector3d lat(-sight.y() * 0.25, sight.x() * 0.25, 0);
  const double w = (*cam.Project(foot + lat) - *cam.Project(foot - lat)).norm();
  return {f.x() - 0.5 * w, h.y(), w, f.y() - h.y()};
}

TEST(MeasureBoxCovarianceTest, LowCameraNoiseIsLongAlongTheLineOfSight) {
  // A camera 1.7 m high looking along the ground (as TUD-Stadtmitte's): the
  // foot row's noise becomes depth noise, metres along the line of sight.
  ASSERT_OK_AND_ASSIGN(
      auto cam, MakeProjectionCamera(LookAt(2000, 320, 240, Eigen::Vector3d(0, 0, 1.7),
                                            Eigen::Vector3d(0, 20, 0)), 640, 480));
  const Eigen::Vector3d foot(1, 20, 0);
  const Box box = PersonBoxAt(*cam, foot);
  const double s = 0.05 * box.height;
  ASSERT_OK_AND_ASSIGN(Eigen::Matrix4d r, MeasureBoxCovariance(*cam, box, {s, s, s, s}));
  EXPECT_NEAR((r - r.transpose()).norm(), 0, 1e-12);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(r.topLeftCorner<2, 2>());
  const double lateral = std::sqrt(es.eigenvalues()(0)), along = std::sqrt(es.eigenvalues()(1));
  const Eigen::Vector2d sight = (foot - cam->Center()).head<2>().normalized();
  EXPECT_GT(std::abs(es.eigenvectors().col(1).dot(sight)), 0.99);
  EXPECT_GT(along, 0.5);  // 20 m away, 5 % of the box height: about a metre
  EXPECT_LT(lateral, 0.1);
  EXPECT_GT(along / lateral, 8);

  // First order: the covariance is J diag(s^2) J^T with J the derivative of
  // MeasureBox; for a small noise the central differences agree with a
  // finer numeric derivative.
  const double e = 0.01;
  ASSERT_OK_AND_ASSIGN(Eigen::Matrix4d small, MeasureBoxCovariance(*cam, box, {e, e, e, e}));
  ASSERT_OK_AND_ASSIGN(BoxGeometry g0, MeasureBox(*cam, box));
  Box down = box;
  down.height += 1e-3;  // foot row only
  ASSERT_OK_AND_ASSIGN(BoxGeometry g1, MeasureBox(*cam, down));
  const Eigen::Vector2d dfoot = (g1.foot_m - g0.foot_m) / 1e-3;
  EXPECT_GT(small(1, 1), e * e * dfoot.y() * dfoot.y() * 0.9);

  // Zero noise: zero covariance.
  ASSERT_OK_AND_ASSIGN(Eigen::Matrix4d zero, MeasureBoxCovariance(*cam, box, {}));
  EXPECT_EQ(zero.norm(), 0);
}

TEST(MeasureBoxCovarianceTest, HighCameraIsLessAnisotropic) {
  // The synthetic camera is 6 m high, looking down: the same pixel noise is
  // far less stretched along the line of sight than for a low camera.
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(SyntheticP(), 640, 480));
  const Box box = PersonBoxAt(*cam, Eigen::Vector3d(3, 10, 0));
  const double s = 0.05 * box.height;
  ASSERT_OK_AND_ASSIGN(Eigen::Matrix4d r, MeasureBoxCovariance(*cam, box, {s, s, s, s}));
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(r.topLeftCorner<2, 2>());
  EXPECT_LT(std::sqrt(es.eigenvalues()(1) / es.eigenvalues()(0)), 5);
  // The head row moves the measured height, not the foot.
  ASSERT_OK_AND_ASSIGN(Eigen::Matrix4d head_only,
                       MeasureBoxCovariance(*cam, box, {0, 0, s, 0}));
  EXPECT_NEAR((head_only.topLeftCorner<2, 2>().norm()), 0, 1e-12);
  EXPECT_GT(head_only(3, 3), 0);
}

TEST(MeasureBoxCovarianceTest, RejectsBadNoiseAndUnmeasurableBoxes) {
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(SyntheticP(), 640, 480));
  const Box box = PersonBoxAt(*cam, Eigen::Vector3d(3, 10, 0));
  EXPECT_THAT(MeasureBoxCovariance(*cam, box, {1, -1, 1, 1}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("foot_y_px")));
  EXPECT_THAT(MeasureBoxCovariance(*cam, box, {1, 1, NAN, 1}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("head_y_px")));
  EXPECT_THAT(MeasureBoxCovariance(*cam, Box{300, -3000, 40, 100}, {1, 1, 1, 1}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("horizon")));
}

}  // namespace
}  // namespace moana::core
