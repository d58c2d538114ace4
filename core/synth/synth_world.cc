#include "core/synth/synth_world.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>

#include "Eigen/Geometry"
#include "Eigen/LU"
#include "opencv2/imgproc.hpp"

namespace moana::core {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kShift = 4;  // sub-pixel bits for OpenCV drawing
constexpr double kScale = 1 << kShift;

// Direction towards the light (unit), from above and slightly from the camera
// side, so people walking towards the camera show a lit front.
const Eigen::Vector3d& LightDir() {
  static const Eigen::Vector3d kLight = Eigen::Vector3d(0.35, -0.45, 0.82).normalized();
  return kLight;
}

cv::Point Fixed(const Eigen::Vector2d& p) {
  return cv::Point(static_cast<int>(std::lround(p.x() * kScale)),
                   static_cast<int>(std::lround(p.y() * kScale)));
}

cv::Scalar Shade(const cv::Scalar& c, double f) {
  return cv::Scalar(std::clamp(c[0] * f, 0.0, 255.0), std::clamp(c[1] * f, 0.0, 255.0),
                    std::clamp(c[2] * f, 0.0, 255.0));
}

double Lambert(const Eigen::Vector3d& normal) {
  return 0.5 + 0.55 * std::max(0.0, normal.dot(LightDir()));
}

uint64_t Hash3(int64_t a, int64_t b, uint64_t seed) {
  uint64_t z = seed ^ (static_cast<uint64_t>(a) * 0x9e3779b97f4a7c15ULL) ^
               (static_cast<uint64_t>(b) * 0xc2b2ae3d27d4eb4fULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// Uniform in [-1, 1) from a hash.
double HashSigned(int64_t a, int64_t b, uint64_t seed) {
  return static_cast<double>(Hash3(a, b, seed) >> 11) * 0x1.0p-52 - 1.0;
}

// Fills a convex polygon given in pixels.
void FillConvex(cv::Mat& img, const std::vector<Eigen::Vector2d>& pts, const cv::Scalar& color) {
  std::vector<cv::Point> fixed;
  fixed.reserve(pts.size());
  for (const auto& p : pts) fixed.push_back(Fixed(p));
  cv::fillConvexPoly(img, fixed, color, cv::LINE_AA, kShift);
}

// The articulated body of a walker in world coordinates.
struct Skeleton {
  Eigen::Vector3d base, fwd, left, up;
  double head_r = 0, arm_t = 0, leg_t = 0, torso_hw = 0, torso_hd = 0, hip_h = 0,
         shoulder_h = 0;
  Eigen::Vector3d head;
  std::array<Eigen::Vector3d, 2> shoulder, hand, hip, foot, toe;  // [0] left, [1] right
};

Skeleton MakeSkeleton(const SynthPerson& p) {
  Skeleton s;
  const double k = p.height_m / 1.75;
  s.base = Eigen::Vector3d(p.pos.x(), p.pos.y(), 0);
  s.fwd = Eigen::Vector3d(std::cos(p.heading), std::sin(p.heading), 0);
  s.left = Eigen::Vector3d(-std::sin(p.heading), std::cos(p.heading), 0);
  s.up = Eigen::Vector3d(0, 0, 1);
  s.head_r = 0.11 * k;
  s.arm_t = 0.085 * k;
  s.leg_t = 0.13 * k;
  s.torso_hw = std::max(0.1, 0.5 * p.width_m - s.arm_t);
  s.torso_hd = 0.11 * k;
  s.hip_h = 0.50 * p.height_m;
  s.shoulder_h = 0.81 * p.height_m;
  s.head = s.base + s.up * (p.height_m - s.head_r);
  const double swing = std::sin(p.phase);
  for (int side = 0; side < 2; ++side) {
    const double sign = side == 0 ? 1.0 : -1.0;
    const Eigen::Vector3d shoulder =
        s.base + s.up * (s.shoulder_h - 0.5 * s.arm_t) + s.left * sign * (s.torso_hw + 0.5 * s.arm_t);
    const double arm_angle = -sign * 0.38 * swing;
    s.shoulder[side] = shoulder;
    s.hand[side] = shoulder + 0.40 * p.height_m *
                                  (std::sin(arm_angle) * s.fwd - std::cos(arm_angle) * s.up);
    const Eigen::Vector3d hip = s.base + s.up * s.hip_h + s.left * sign * 0.5 * s.torso_hw;
    const double leg_angle = sign * 0.42 * swing;
    s.hip[side] = hip;
    s.foot[side] = hip + (s.hip_h - 0.5 * s.leg_t) *
                             (std::sin(leg_angle) * s.fwd - std::cos(leg_angle) * s.up);
    s.toe[side] = s.foot[side] + 0.17 * k * s.fwd;
  }
  return s;
}

// Draws a limb of `thickness_m` from a to b with rounded ends.
void DrawLimb(const SynthCamera& cam, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
              double thickness_m, const cv::Scalar& color, cv::Mat& img) {
  const auto pa = cam.Project(a);
  const auto pb = cam.Project(b);
  if (!pa || !pb) return;
  const double depth = cam.Depth(0.5 * (a + b));
  const int thick = std::max(1, static_cast<int>(std::lround(thickness_m * cam.focal_px / depth)));
  cv::line(img, Fixed(*pa), Fixed(*pb), color, thick, cv::LINE_AA, kShift);
}

void DrawDisc(const SynthCamera& cam, const Eigen::Vector3d& c, double radius_m,
              const cv::Scalar& color, cv::Mat& img) {
  const auto pc = cam.Project(c);
  if (!pc) return;
  const double r = radius_m * cam.focal_px / cam.Depth(c);
  cv::circle(img, Fixed(*pc), std::max(1, static_cast<int>(std::lround(r * kScale))), color, -1,
             cv::LINE_AA, kShift);
}

// One face of a box: four corners in order and the outward normal.
struct Face {
  std::array<Eigen::Vector3d, 4> corner;
  Eigen::Vector3d normal;
  int role;  // 0 front (+fwd), 1 back, 2 left, 3 right, 4 top
};

// Faces of the box centred at `base` (on its bottom) spanned by unit axes
// `ax` (front), `ay` (left), `up`, half sizes hx, hy and height from z0 to z1.
std::array<Face, 5> BoxFaces(const Eigen::Vector3d& base, const Eigen::Vector3d& ax,
                             const Eigen::Vector3d& ay, double hx, double hy, double z0,
                             double z1) {
  const Eigen::Vector3d up(0, 0, 1);
  auto p = [&](double sx, double sy, double z) {
    return Eigen::Vector3d(base + ax * sx * hx + ay * sy * hy + up * z);
  };
  std::array<Face, 5> f;
  // Corners go bottom-right, bottom-left, top-left, top-right as seen from
  // outside, so a pattern's (u, v) is (across, up).
  f[0] = {{p(1, -1, z0), p(1, 1, z0), p(1, 1, z1), p(1, -1, z1)}, ax, 0};
  f[1] = {{p(-1, 1, z0), p(-1, -1, z0), p(-1, -1, z1), p(-1, 1, z1)}, -ax, 1};
  f[2] = {{p(1, 1, z0), p(-1, 1, z0), p(-1, 1, z1), p(1, 1, z1)}, ay, 2};
  f[3] = {{p(-1, -1, z0), p(1, -1, z0), p(1, -1, z1), p(-1, -1, z1)}, -ay, 3};
  f[4] = {{p(1, -1, z1), p(1, 1, z1), p(-1, 1, z1), p(-1, -1, z1)}, up, 4};
  return f;
}

bool FaceVisible(const SynthCamera& cam, const Face& f) {
  const Eigen::Vector3d centre = 0.25 * (f.corner[0] + f.corner[1] + f.corner[2] + f.corner[3]);
  return f.normal.dot(cam.center - centre) > 0;
}

// Point (u, v) in [0, 1]^2 on a face (u across, v up).
Eigen::Vector3d FacePoint(const Face& f, double u, double v) {
  const Eigen::Vector3d bottom = f.corner[0] + u * (f.corner[1] - f.corner[0]);
  const Eigen::Vector3d top = f.corner[3] + u * (f.corner[2] - f.corner[3]);
  return bottom + v * (top - bottom);
}

bool ProjectAll(const SynthCamera& cam, const std::vector<Eigen::Vector3d>& world,
                std::vector<Eigen::Vector2d>* px) {
  px->clear();
  for (const auto& w : world) {
    const auto p = cam.Project(w);
    if (!p) return false;
    px->push_back(*p);
  }
  return true;
}

void DrawFacePatch(const SynthCamera& cam, const Face& f, double u0, double u1, double v0,
                   double v1, const cv::Scalar& color, cv::Mat& img) {
  std::vector<Eigen::Vector2d> px;
  if (ProjectAll(cam, {FacePoint(f, u0, v0), FacePoint(f, u1, v0), FacePoint(f, u1, v1),
                       FacePoint(f, u0, v1)},
                 &px)) {
    FillConvex(img, px, color);
  }
}

void DrawTorso(const SynthCamera& cam, const SynthPerson& p, const Skeleton& s, cv::Mat& img) {
  const auto faces =
      BoxFaces(s.base, s.fwd, s.left, s.torso_hd, s.torso_hw, s.hip_h - 0.03, s.shoulder_h + 0.02);
  for (const Face& f : faces) {
    if (!FaceVisible(cam, f)) continue;
    const cv::Scalar base = f.role == 1 ? p.look.shirt_back : p.look.shirt;
    const double light = Lambert(f.normal);
    DrawFacePatch(cam, f, 0, 1, 0, 1, Shade(base, light), img);
    if (f.role == 0) {
      const cv::Scalar accent = Shade(p.look.accent, light);
      switch (p.look.pattern) {
        case 0:
          for (double v0 : {0.14, 0.40, 0.66}) DrawFacePatch(cam, f, 0, 1, v0, v0 + 0.14, accent, img);
          break;
        case 1:
          DrawFacePatch(cam, f, 0.28, 0.72, 0.42, 0.80, accent, img);
          break;
        default:
          DrawFacePatch(cam, f, 0.36, 0.64, 0, 1, accent, img);
          break;
      }
    } else if (f.role == 1) {
      // A collar band on the back, in the shirt's own darker shade.
      DrawFacePatch(cam, f, 0, 1, 0.9, 1, Shade(base, light * 0.7), img);
    }
  }
}

void DrawHead(const SynthCamera& cam, const SynthPerson& p, const Skeleton& s, cv::Mat& img) {
  const bool facing_away = s.fwd.dot(cam.center - s.head) < 0;
  const cv::Scalar skin = Shade(p.look.skin, 0.95);
  const cv::Scalar hair = Shade(p.look.hair, 0.9);
  DrawLimb(cam, s.head - s.up * 1.6 * s.head_r, s.head - s.up * 0.6 * s.head_r, 0.9 * s.head_r, skin,
           img);  // neck
  if (facing_away) {
    DrawDisc(cam, s.head, s.head_r, hair, img);
  } else {
    DrawDisc(cam, s.head + s.up * 0.25 * s.head_r - s.fwd * 0.2 * s.head_r, 0.95 * s.head_r, hair,
             img);
    DrawDisc(cam, s.head - s.up * 0.12 * s.head_r + s.fwd * 0.1 * s.head_r, 0.86 * s.head_r, skin,
             img);
  }
}

}  // namespace

std::optional<Eigen::Vector2d> SynthCamera::Project(const Eigen::Vector3d& world_m) const {
  const Eigen::Vector3d h = projection * world_m.homogeneous();
  if (Depth(world_m) < 0.1 || std::abs(h.z()) < 1e-12) return std::nullopt;
  return Eigen::Vector2d(h.x() / h.z(), h.y() / h.z());
}

std::optional<Eigen::Vector2d> SynthCamera::GroundAt(const Eigen::Vector2d& pixel) const {
  const Eigen::Vector3d g = image_to_ground * pixel.homogeneous();
  if (std::abs(g.z()) < 1e-12) return std::nullopt;
  const Eigen::Vector2d ground(g.x() / g.z(), g.y() / g.z());
  if (Depth(Eigen::Vector3d(ground.x(), ground.y(), 0)) <= 0) return std::nullopt;
  return ground;
}

double SynthCamera::Depth(const Eigen::Vector3d& world_m) const {
  return forward.dot(world_m - center);
}

SynthCamera MakeSynthCamera(int width, int height, double height_m, double tilt_deg,
                            double hfov_deg) {
  return MakeSynthCamera(width, height, height_m, tilt_deg, hfov_deg, /*yaw_deg=*/0);
}

SynthCamera MakeSynthCamera(int width, int height, double height_m, double tilt_deg,
                            double hfov_deg, double yaw_deg) {
  SynthCamera cam;
  cam.width = width;
  cam.height = height;
  cam.focal_px = 0.5 * width / std::tan(0.5 * hfov_deg * kPi / 180.0);
  const double t = tilt_deg * kPi / 180.0;
  Eigen::Matrix3d k;
  k << cam.focal_px, 0, 0.5 * width, 0, cam.focal_px, 0.5 * height, 0, 0, 1;
  Eigen::Matrix3d r;
  r << 1, 0, 0,                             //
      0, -std::sin(t), -std::cos(t),        //
      0, std::cos(t), -std::sin(t);
  if (yaw_deg != 0) {
    // The camera axes turn with the world rotation Rz(-yaw) (counter-clockwise
    // seen from above is to the left); the rows of r are those axes.
    const Eigen::Matrix3d turn = Eigen::AngleAxisd(-yaw_deg * kPi / 180.0, Eigen::Vector3d::UnitZ())
                                     .toRotationMatrix();
    r = (r * turn.transpose()).eval();
  }
  cam.center = Eigen::Vector3d(0, 0, height_m);
  cam.forward = r.row(2).transpose();
  Eigen::Matrix<double, 3, 4> rt;
  rt.leftCols<3>() = r;
  rt.col(3) = -r * cam.center;
  cam.projection = k * rt;
  cam.ground_to_image.col(0) = cam.projection.col(0);
  cam.ground_to_image.col(1) = cam.projection.col(1);
  cam.ground_to_image.col(2) = cam.projection.col(3);
  cam.image_to_ground = cam.ground_to_image.inverse();
  return cam;
}

SynthRegion ComputeRegion(const SynthCamera& camera, double far_m) {
  const double w = camera.width, h = camera.height;
  SynthRegion region;
  const auto bottom = camera.GroundAt(Eigen::Vector2d(0.5 * w, h));
  region.y_min = bottom ? std::max(0.5, bottom->y() - 0.8) : 0.5;
  // The far edge: the farthest ground seen at 22 % of the image height (so a
  // person standing there is still mostly in view), capped at far_m.
  double far = far_m;
  const auto top = camera.GroundAt(Eigen::Vector2d(0.5 * w, 0.22 * h));
  if (top) far = std::min(far, top->y());
  region.y_max = std::max(region.y_min + 2.0, far);
  // Half width: the image's half width at the middle depth of the region.
  const double mid = 0.5 * (region.y_min + region.y_max);
  const Eigen::Vector3d mid_px = camera.ground_to_image * Eigen::Vector3d(0, mid, 1);
  const double mid_row = mid_px.y() / mid_px.z();
  const auto edge = camera.GroundAt(Eigen::Vector2d(w, mid_row));
  const double half = edge ? std::abs(edge->x()) : 5.0;
  region.x_min = -half;
  region.x_max = half;
  return region;
}

SynthLook RandomLook(common::Rng& rng, bool similar) {
  // BGR palettes.
  static const std::array<cv::Scalar, 14> kShirts = {
      cv::Scalar(40, 40, 170),   cv::Scalar(160, 70, 30),  cv::Scalar(40, 140, 40),
      cv::Scalar(30, 160, 200),  cv::Scalar(130, 40, 120), cv::Scalar(200, 200, 205),
      cv::Scalar(45, 45, 50),    cv::Scalar(90, 120, 160), cv::Scalar(170, 150, 60),
      cv::Scalar(60, 90, 220),   cv::Scalar(110, 110, 110), cv::Scalar(30, 80, 120),
      cv::Scalar(200, 120, 150), cv::Scalar(80, 180, 150)};
  static const std::array<cv::Scalar, 6> kPants = {
      cv::Scalar(110, 60, 35), cv::Scalar(40, 40, 40),   cv::Scalar(90, 110, 120),
      cv::Scalar(60, 60, 70),  cv::Scalar(150, 140, 130), cv::Scalar(30, 50, 80)};
  static const std::array<cv::Scalar, 4> kSkin = {cv::Scalar(150, 175, 220), cv::Scalar(110, 140, 190),
                                                  cv::Scalar(70, 95, 140), cv::Scalar(45, 65, 100)};
  static const std::array<cv::Scalar, 4> kHair = {cv::Scalar(20, 25, 30), cv::Scalar(30, 50, 80),
                                                  cv::Scalar(60, 110, 160), cv::Scalar(140, 140, 140)};
  auto jitter = [&](const cv::Scalar& c, double amount) {
    cv::Scalar out;
    for (int i = 0; i < 3; ++i) out[i] = std::clamp(c[i] + amount * (2 * rng.Uniform() - 1), 0.0, 255.0);
    return out;
  };
  SynthLook look;
  if (similar) {
    look.shirt = jitter(cv::Scalar(55, 55, 150), 6);
    look.pants = jitter(cv::Scalar(100, 60, 40), 6);
    look.skin = jitter(kSkin[1], 6);
    look.hair = jitter(kHair[0], 4);
    look.pattern = 1;
  } else {
    look.shirt = jitter(kShirts[rng.Below(kShirts.size())], 25);
    look.pants = jitter(kPants[rng.Below(kPants.size())], 15);
    look.skin = jitter(kSkin[rng.Below(kSkin.size())], 10);
    look.hair = jitter(kHair[rng.Below(kHair.size())], 10);
    look.pattern = static_cast<int>(rng.Below(3));
  }
  look.shirt_back = Shade(look.shirt, 0.88);
  const double luma = 0.114 * look.shirt[0] + 0.587 * look.shirt[1] + 0.299 * look.shirt[2];
  look.accent = luma > 120 ? cv::Scalar(25, 25, 30) : cv::Scalar(235, 240, 240);
  look.shoes = cv::Scalar(25, 25, 25);
  return look;
}

std::optional<Box> PersonBox(const SynthCamera& camera, const SynthPerson& person) {
  const Skeleton s = MakeSkeleton(person);
  const auto foot = camera.Project(s.base);
  if (!foot) return std::nullopt;
  struct Pt {
    Eigen::Vector3d p;
    double r;
  };
  std::vector<Pt> pts = {{s.head + s.up * s.head_r, 0}, {s.head, s.head_r}};
  for (int side = 0; side < 2; ++side) {
    pts.push_back({s.shoulder[side], 0.5 * s.arm_t});
    pts.push_back({s.hand[side], 0.5 * s.arm_t});
    pts.push_back({s.hip[side], 0.5 * s.leg_t});
    pts.push_back({s.foot[side], 0.5 * s.leg_t});
    pts.push_back({s.toe[side], 0.04});
  }
  double half = 0, top = foot->y();
  for (const Pt& q : pts) {
    const auto px = camera.Project(q.p);
    if (!px) return std::nullopt;
    const double r = q.r * camera.focal_px / camera.Depth(q.p);
    half = std::max(half, std::abs(px->x() - foot->x()) + r);
    top = std::min(top, px->y() - r);
  }
  Box box;
  box.left = foot->x() - half;
  box.width = 2 * half;
  box.top = top;
  box.height = foot->y() - top;
  if (box.width <= 0 || box.height <= 0) return std::nullopt;
  return box;
}

std::vector<cv::Point2d> OccluderOutline(const SynthCamera& camera, const SynthOccluder& occ) {
  std::vector<cv::Point2f> corners;
  for (int i = 0; i < 8; ++i) {
    const Eigen::Vector3d w(occ.center.x() + ((i & 1) ? 0.5 : -0.5) * occ.size_m.x(),
                            occ.center.y() + ((i & 2) ? 0.5 : -0.5) * occ.size_m.y(),
                            (i & 4) ? occ.size_m.z() : 0.0);
    const auto p = camera.Project(w);
    if (!p) return {};
    corners.emplace_back(static_cast<float>(p->x()), static_cast<float>(p->y()));
  }
  std::vector<cv::Point2f> hull;
  cv::convexHull(corners, hull);
  std::vector<cv::Point2d> out(hull.begin(), hull.end());
  return out;
}

double PaintDepth(const SynthCamera& camera, const Eigen::Vector2d& ground_point) {
  return camera.Depth(Eigen::Vector3d(ground_point.x(), ground_point.y(), 0));
}

void DrawPerson(const SynthCamera& cam, const SynthPerson& p, cv::Mat& img) {
  const Skeleton s = MakeSkeleton(p);
  // Parts: 0/1 legs, 2/3 arms, 4 torso; the head is always drawn last.
  struct Part {
    double depth;
    int kind;
  };
  std::array<Part, 5> parts;
  for (int side = 0; side < 2; ++side) {
    parts[side] = {cam.Depth(0.5 * (s.hip[side] + s.foot[side])), side};
    parts[2 + side] = {cam.Depth(0.5 * (s.shoulder[side] + s.hand[side])), 2 + side};
  }
  parts[4] = {cam.Depth(s.base + s.up * 0.5 * (s.hip_h + s.shoulder_h)), 4};
  std::stable_sort(parts.begin(), parts.end(),
                   [](const Part& a, const Part& b) { return a.depth > b.depth; });
  const double limb_light = Lambert((cam.center - s.base).normalized());
  for (const Part& part : parts) {
    if (part.kind < 2) {
      const int side = part.kind;
      DrawLimb(cam, s.hip[side], s.foot[side], s.leg_t, Shade(p.look.pants, limb_light * 0.92), img);
      DrawLimb(cam, s.foot[side], s.toe[side], 0.07, p.look.shoes, img);
    } else if (part.kind < 4) {
      const int side = part.kind - 2;
      const Eigen::Vector3d elbow = s.shoulder[side] + 0.55 * (s.hand[side] - s.shoulder[side]);
      DrawLimb(cam, s.shoulder[side], elbow, s.arm_t, Shade(p.look.shirt, limb_light * 0.85), img);
      DrawLimb(cam, elbow, s.hand[side], 0.8 * s.arm_t, Shade(p.look.skin, limb_light), img);
    } else {
      DrawTorso(cam, p, s, img);
    }
  }
  DrawHead(cam, p, s, img);
}

namespace {

// Multiplies the pixels under a blurred convex polygon by (1 - strength).
void SoftDarken(const std::vector<Eigen::Vector2d>& poly, double strength, int blur_px,
                cv::Mat& img) {
  if (poly.empty()) return;
  double x0 = 1e18, y0 = 1e18, x1 = -1e18, y1 = -1e18;
  for (const auto& p : poly) {
    x0 = std::min(x0, p.x());
    y0 = std::min(y0, p.y());
    x1 = std::max(x1, p.x());
    y1 = std::max(y1, p.y());
  }
  const int pad = blur_px + 2;
  const cv::Rect full(static_cast<int>(std::floor(x0)) - pad, static_cast<int>(std::floor(y0)) - pad,
                      static_cast<int>(std::ceil(x1 - x0)) + 2 * pad + 1,
                      static_cast<int>(std::ceil(y1 - y0)) + 2 * pad + 1);
  if (full.width <= 0 || full.height <= 0 || full.width > 4 * img.cols ||
      full.height > 4 * img.rows) {
    return;
  }
  const cv::Rect roi = full & cv::Rect(0, 0, img.cols, img.rows);
  if (roi.empty()) return;
  cv::Mat mask = cv::Mat::zeros(full.size(), CV_8U);
  std::vector<cv::Point> fixed;
  for (const auto& p : poly) fixed.push_back(Fixed(p - Eigen::Vector2d(full.x, full.y)));
  cv::fillConvexPoly(mask, fixed, cv::Scalar(255), cv::LINE_AA, kShift);
  if (blur_px > 0) {
    const int k = 2 * blur_px + 1;
    cv::blur(mask, mask, cv::Size(k, k));
  }
  const cv::Rect in_mask(roi.x - full.x, roi.y - full.y, roi.width, roi.height);
  const int s = static_cast<int>(std::lround(strength * 256));
  for (int y = 0; y < roi.height; ++y) {
    const uint8_t* m = mask.ptr<uint8_t>(in_mask.y + y) + in_mask.x;
    uint8_t* px = img.ptr<uint8_t>(roi.y + y) + 3 * roi.x;
    for (int x = 0; x < roi.width; ++x) {
      if (m[x] == 0) continue;
      const int keep = 65536 - s * m[x];  // 16.16 fixed point
      for (int c = 0; c < 3; ++c) px[3 * x + c] = static_cast<uint8_t>((px[3 * x + c] * keep) >> 16);
    }
  }
}

}  // namespace

void DrawPersonShadow(const SynthCamera& cam, const SynthPerson& p, cv::Mat& img) {
  const double k = p.height_m / 1.75;
  const Eigen::Vector2d f(std::cos(p.heading), std::sin(p.heading));
  const Eigen::Vector2d l(-f.y(), f.x());
  const Eigen::Vector2d centre = p.pos - 0.25 * Eigen::Vector2d(LightDir().x(), LightDir().y());
  std::vector<Eigen::Vector2d> poly;
  for (int i = 0; i < 20; ++i) {
    const double a = 2 * kPi * i / 20;
    const Eigen::Vector2d g = centre + f * 0.38 * k * std::cos(a) + l * 0.30 * k * std::sin(a);
    const auto px = cam.Project(Eigen::Vector3d(g.x(), g.y(), 0));
    if (!px) return;
    poly.push_back(*px);
  }
  const double person_px = p.height_m * cam.focal_px / std::max(0.5, cam.Depth(Eigen::Vector3d(p.pos.x(), p.pos.y(), 0)));
  SoftDarken(poly, 0.42, std::clamp(static_cast<int>(person_px / 30), 1, 6), img);
}

void DrawOccluder(const SynthCamera& cam, const SynthOccluder& occ, cv::Mat& img) {
  const auto faces = BoxFaces(Eigen::Vector3d(occ.center.x(), occ.center.y(), 0),
                              Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, 1, 0), 0.5 * occ.size_m.x(),
                              0.5 * occ.size_m.y(), 0, occ.size_m.z());
  for (const Face& f : faces) {
    if (!FaceVisible(cam, f)) continue;
    const double light = Lambert(f.normal);
    DrawFacePatch(cam, f, 0, 1, 0, 1, Shade(occ.color, light), img);
    if (f.role != 4) {
      // A darker plinth and a band near the top: texture that a tracker
      // could otherwise mistake for nothing.
      DrawFacePatch(cam, f, 0, 1, 0, 0.08, Shade(occ.color, light * 0.7), img);
      DrawFacePatch(cam, f, 0, 1, 0.78, 0.84, Shade(occ.color, light * 1.15), img);
    }
  }
}

void DrawOccluderShadow(const SynthCamera& cam, const SynthOccluder& occ, cv::Mat& img) {
  const Eigen::Vector2d offset =
      -Eigen::Vector2d(LightDir().x(), LightDir().y()) / LightDir().z() * 0.5 * occ.size_m.z();
  std::vector<cv::Point2f> pts;
  for (int i = 0; i < 8; ++i) {
    Eigen::Vector2d g(occ.center.x() + ((i & 1) ? 0.5 : -0.5) * occ.size_m.x(),
                      occ.center.y() + ((i & 2) ? 0.5 : -0.5) * occ.size_m.y());
    if (i & 4) g += offset;
    const auto px = cam.Project(Eigen::Vector3d(g.x(), g.y(), 0));
    if (!px) return;
    pts.emplace_back(static_cast<float>(px->x()), static_cast<float>(px->y()));
  }
  std::vector<cv::Point2f> hull;
  cv::convexHull(pts, hull);
  std::vector<Eigen::Vector2d> poly;
  for (const auto& h : hull) poly.emplace_back(h.x, h.y);
  SoftDarken(poly, 0.35, 3, img);
}

cv::Mat RenderBackground(const SynthCamera& cam, const SynthRegion& region, uint64_t seed) {
  cv::Mat img(cam.height, cam.width, CV_8UC3);
  const double tile_m = 0.9;
  const Eigen::Matrix3d& hinv = cam.image_to_ground;
  const double backdrop_y = region.y_max + 6.0;
  for (int v = 0; v < cam.height; ++v) {
    uint8_t* row = img.ptr<uint8_t>(v);
    for (int u = 0; u < cam.width; ++u) {
      const double uc = u + 0.5, vc = v + 0.5;
      const double gz = hinv(2, 0) * uc + hinv(2, 1) * vc + hinv(2, 2);
      double b, g, r;
      const double gx = (hinv(0, 0) * uc + hinv(0, 1) * vc + hinv(0, 2)) / gz;
      const double gy = (hinv(1, 0) * uc + hinv(1, 1) * vc + hinv(1, 2)) / gz;
      const bool ground = gz != 0 && cam.Depth(Eigen::Vector3d(gx, gy, 0)) > 0 && gy < backdrop_y;
      if (!ground) {
        // A building facade: vertical panels with windows.
        const int panel = u / std::max(8, cam.width / 24);
        const double shade = 0.85 + 0.15 * HashSigned(panel, 0, seed ^ 0x77);
        const bool window = ((v / std::max(6, cam.height / 30)) % 3 == 1) && (u % std::max(8, cam.width / 24)) > 3;
        b = (window ? 120 : 150) * shade;
        g = (window ? 105 : 150) * shade;
        r = (window ? 80 : 160) * shade;
      } else {
        const double tx = gx / tile_m, ty = gy / tile_m;
        const int64_t ix = static_cast<int64_t>(std::floor(tx));
        const int64_t iy = static_cast<int64_t>(std::floor(ty));
        const double fx = tx - ix, fy = ty - iy;
        const bool inside = region.Contains(Eigen::Vector2d(gx, gy), 1.5);
        const double tile = 12 * HashSigned(ix, iy, seed);
        const double fine = 7 * HashSigned(static_cast<int64_t>(std::floor(gx * 9)),
                                           static_cast<int64_t>(std::floor(gy * 9)), seed ^ 0x55);
        const double grain = 5 * HashSigned(u, v, seed ^ 0x99);
        const bool grout = fx < 0.05 || fy < 0.05;
        double base_b = inside ? 118 : 85, base_g = inside ? 126 : 110, base_r = inside ? 134 : 95;
        const double t = (grout && inside ? -35 : tile) + fine + grain;
        b = base_b + t;
        g = base_g + t;
        r = base_r + t;
      }
      row[3 * u + 0] = static_cast<uint8_t>(std::clamp(b, 0.0, 255.0));
      row[3 * u + 1] = static_cast<uint8_t>(std::clamp(g, 0.0, 255.0));
      row[3 * u + 2] = static_cast<uint8_t>(std::clamp(r, 0.0, 255.0));
    }
  }
  return img;
}

cv::Mat RenderWorldBackground(const SynthCamera& cam, const SynthRegion& region, uint64_t seed) {
  cv::Mat img(cam.height, cam.width, CV_8UC3);
  const double tile_m = 0.9;
  const double backdrop_m = region.y_max + 6.0;  // radius of the facade around the camera foot
  const double facade_top_m = 14.0;
  const double panel_m = 2.0, storey_m = 1.4;
  // Pixel (u, v, 1) -> world ray direction: the inverse of K R.
  const Eigen::Matrix3d ray = cam.projection.leftCols<3>().inverse();
  const double ch = cam.center.z();
  for (int v = 0; v < cam.height; ++v) {
    uint8_t* row = img.ptr<uint8_t>(v);
    for (int u = 0; u < cam.width; ++u) {
      const Eigen::Vector3d d = ray * Eigen::Vector3d(u + 0.5, v + 0.5, 1);
      double b, g, r;
      bool ground = false;
      double gx = 0, gy = 0;
      if (d.z() < 0) {
        const double t = -ch / d.z();
        gx = t * d.x();
        gy = t * d.y();
        ground = std::hypot(gx, gy) < backdrop_m;
      }
      if (ground) {
        const double tx = gx / tile_m, ty = gy / tile_m;
        const int64_t ix = static_cast<int64_t>(std::floor(tx));
        const int64_t iy = static_cast<int64_t>(std::floor(ty));
        const double fx = tx - ix, fy = ty - iy;
        const bool inside = region.Contains(Eigen::Vector2d(gx, gy), 1.5);
        const double tile = 12 * HashSigned(ix, iy, seed);
        const double fine = 7 * HashSigned(static_cast<int64_t>(std::floor(gx * 9)),
                                           static_cast<int64_t>(std::floor(gy * 9)), seed ^ 0x55);
        const double grain = 5 * HashSigned(static_cast<int64_t>(std::floor(gx * 40)),
                                            static_cast<int64_t>(std::floor(gy * 40)), seed ^ 0x99);
        const bool grout = fx < 0.05 || fy < 0.05;
        const double t = (grout && inside ? -35 : tile) + fine + grain;
        b = (inside ? 118 : 85) + t;
        g = (inside ? 126 : 110) + t;
        r = (inside ? 134 : 95) + t;
      } else {
        const double horiz = std::hypot(d.x(), d.y());
        const double z = horiz > 1e-12 ? ch + backdrop_m / horiz * d.z() : facade_top_m + 1;
        if (z > facade_top_m) {
          const double up = std::clamp((z - facade_top_m) / (4 * facade_top_m), 0.0, 1.0);
          b = 215 - 30 * up;
          g = 190 - 25 * up;
          r = 165 - 30 * up;
        } else {
          // Panels along the arc, windows by storey: a texture that moves
          // with the azimuth the camera looks at.
          const double arc = backdrop_m * std::atan2(d.x(), d.y());
          const int64_t panel = static_cast<int64_t>(std::floor(arc / panel_m));
          const double in_panel = arc / panel_m - panel;
          const double shade = 0.85 + 0.15 * HashSigned(panel, 0, seed ^ 0x77);
          const bool window = static_cast<int64_t>(std::floor(z / storey_m)) % 3 == 1 && in_panel > 0.2;
          b = (window ? 120 : 150) * shade;
          g = (window ? 105 : 150) * shade;
          r = (window ? 80 : 160) * shade;
        }
      }
      row[3 * u + 0] = static_cast<uint8_t>(std::clamp(b, 0.0, 255.0));
      row[3 * u + 1] = static_cast<uint8_t>(std::clamp(g, 0.0, 255.0));
      row[3 * u + 2] = static_cast<uint8_t>(std::clamp(r, 0.0, 255.0));
    }
  }
  return img;
}

double Gaussian(common::Rng& rng) {
  const double u1 = 1.0 - rng.Uniform();  // (0, 1]
  const double u2 = rng.Uniform();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2 * kPi * u2);
}

}  // namespace moana::core
