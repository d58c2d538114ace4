// The world behind `moana synth`: a calibrated static pinhole camera over a
// ground plane, static occluders, and articulated walkers that move on the
// plane and are rendered with OpenCV drawing in painter's order. Everything
// here is deterministic: the same inputs (and Rng states) give the same
// pixels and numbers. synth.h drives it; tests use it to render single people.
//
// World frame: metres, Z up, ground Z = 0. The camera stands at (0, 0, h) and
// looks along +Y, pitched down (turned by a yaw when it pans).
//
// Example:
//   SynthCamera cam = MakeSynthCamera(640, 480, /*height_m=*/5, /*tilt_deg=*/30,
//                                     /*hfov_deg=*/60);
//   SynthPerson p = ...;  // pos, heading, look
//   cv::Mat img(480, 640, CV_8UC3, cv::Scalar(90, 90, 90));
//   DrawPerson(cam, p, img);
//   Box box = PersonBox(cam, p);  // bottom centre = Project(foot point)
#ifndef MOANA_CORE_SYNTH_SYNTH_WORLD_H_
#define MOANA_CORE_SYNTH_SYNTH_WORLD_H_

#include <optional>
#include <vector>

#include "Eigen/Core"
#include "core/common/random.h"
#include "core/common/types.h"
#include "opencv2/core.hpp"

namespace moana::core {

// A distortion-free pinhole camera with square pixels and the principal point
// at the image centre.
struct SynthCamera {
  Eigen::Matrix<double, 3, 4> projection;  // world (X, Y, Z, 1) -> pixels
  Eigen::Matrix3d ground_to_image;         // (X, Y, 1) on Z = 0 -> pixels
  Eigen::Matrix3d image_to_ground;         // its inverse
  Eigen::Vector3d center;                  // camera centre, metres
  Eigen::Vector3d forward;                 // optical axis (unit)
  double focal_px = 0;
  int width = 0;
  int height = 0;

  // Pixel of a world point; nullopt when it is less than 0.1 m in front.
  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& world_m) const;
  // Ground point (Z = 0) seen at `pixel`; nullopt above the horizon.
  std::optional<Eigen::Vector2d> GroundAt(const Eigen::Vector2d& pixel) const;
  // Distance along the optical axis (camera-frame z) of a world point.
  double Depth(const Eigen::Vector3d& world_m) const;
};

// `tilt_deg` is the angle of the optical axis below the horizontal,
// `hfov_deg` the horizontal field of view. Arguments are assumed valid
// (SynthOptions::Validate checks them).
SynthCamera MakeSynthCamera(int width, int height, double height_m, double tilt_deg,
                            double hfov_deg);
// The same camera turned by `yaw_deg` about the vertical through its centre,
// positive to the right. yaw_deg = 0 gives exactly the camera above, bit for
// bit (static sequences must not change).
SynthCamera MakeSynthCamera(int width, int height, double height_m, double tilt_deg,
                            double hfov_deg, double yaw_deg);

// The rectangle of ground people walk in: X in [x_min, x_max], Y in
// [y_min, y_max] (metres).
struct SynthRegion {
  double x_min = 0, x_max = 0, y_min = 0, y_max = 0;
  bool Contains(const Eigen::Vector2d& p, double margin_m = 0) const {
    return p.x() >= x_min - margin_m && p.x() <= x_max + margin_m && p.y() >= y_min - margin_m &&
           p.y() <= y_max + margin_m;
  }
};

// The part of the ground in view, at most `far_m` from the camera foot.
SynthRegion ComputeRegion(const SynthCamera& camera, double far_m);

// Clothes and body colours (BGR). The front of the shirt carries a pattern in
// `accent` (stripes or a logo) that the back lacks.
struct SynthLook {
  cv::Scalar shirt;
  cv::Scalar shirt_back;
  cv::Scalar accent;
  cv::Scalar pants;
  cv::Scalar skin;
  cv::Scalar hair;
  cv::Scalar shoes;
  int pattern = 0;  // 0: horizontal stripes, 1: square logo, 2: vertical band
};

// A random look; `similar` draws every look from one fixed palette with a
// few levels of jitter, so people are hard to tell apart.
SynthLook RandomLook(common::Rng& rng, bool similar);

struct SynthPerson {
  int id = 0;  // 1-based ground-truth id
  bool alive = true;
  Eigen::Vector2d pos = Eigen::Vector2d::Zero();  // foot point on the ground
  double heading = 0;                             // walking direction, radians from +X
  double speed_mps = 1.3;
  double phase = 0;  // gait phase, radians
  double height_m = 1.75;
  double width_m = 0.5;  // shoulder width including the arms
  Eigen::Vector2d goal = Eigen::Vector2d::Zero();
  int leader = -1;             // index of the group leader, -1 when walking alone
  double group_offset_m = 0;   // lateral offset from the leader (left positive)
  double wander = 0;           // smooth random heading offset, radians
  double visibility = 1;       // unoccluded in-image fraction in the last frame
  bool turned_while_hidden = false;  // turned during the current hidden spell
  SynthLook look;
};

// A static box on the ground: centre (x, y), size along X, Y and Z.
struct SynthOccluder {
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  Eigen::Vector3d size_m = Eigen::Vector3d(0.5, 0.5, 3.0);
  cv::Scalar color = cv::Scalar(150, 150, 150);
};

// The tight-in-height box of a person, symmetric about its foot point: bottom
// centre is exactly the projection of the foot point (pos, 0), top is the
// highest projected body point (head top), and the half-width is the largest
// horizontal reach of any body part (arms and legs included). nullopt when
// the person is behind the camera.
std::optional<Box> PersonBox(const SynthCamera& camera, const SynthPerson& person);

// The convex image outline of an occluder (empty when behind the camera).
std::vector<cv::Point2d> OccluderOutline(const SynthCamera& camera, const SynthOccluder& occ);

// Depth along the optical axis of a ground point (a foot point, an occluder
// centre): the painter's order key (larger is drawn first).
double PaintDepth(const SynthCamera& camera, const Eigen::Vector2d& ground_point);

// Draws a person (shaded body, front/back-dependent clothes) onto `img`
// (CV_8UC3). No shadow.
void DrawPerson(const SynthCamera& camera, const SynthPerson& person, cv::Mat& img);
// Darkens a soft ellipse on the ground under the person.
void DrawPersonShadow(const SynthCamera& camera, const SynthPerson& person, cv::Mat& img);
void DrawOccluder(const SynthCamera& camera, const SynthOccluder& occ, cv::Mat& img);
void DrawOccluderShadow(const SynthCamera& camera, const SynthOccluder& occ, cv::Mat& img);

// The textured ground (tiles, per-tile shade, value noise) and a backdrop
// above the far edge of the region. Deterministic in `seed`.
cv::Mat RenderBackground(const SynthCamera& camera, const SynthRegion& region, uint64_t seed);
// The same kind of scene for a moving camera: every pixel is a function of
// the world point it sees (ground tiles and grain out to a circular backdrop,
// a facade on that circle, sky above), so the texture moves with the scene as
// the camera turns. RenderBackground's facade and grain are fixed in the
// image instead; it stays as it is so static sequences keep their bytes.
cv::Mat RenderWorldBackground(const SynthCamera& camera, const SynthRegion& region,
                              uint64_t seed);

// A standard normal deviate (Box-Muller on two draws).
double Gaussian(common::Rng& rng);

}  // namespace moana::core

#endif  // MOANA_CORE_SYNTH_SYNTH_WORLD_H_
