// Plain value types shared by every part of the core: image boxes and
// detections. No behaviour beyond small geometric helpers.
#ifndef MOANA_CORE_COMMON_TYPES_H_
#define MOANA_CORE_COMMON_TYPES_H_

#include <algorithm>
#include <cstdint>

namespace moana::core {

// An axis-aligned box in image pixels (MOTChallenge convention: left, top,
// width, height; the pixel grid's origin is the top-left corner).
struct Box {
  double left = 0;
  double top = 0;
  double width = 0;
  double height = 0;

  double right() const { return left + width; }
  double bottom() const { return top + height; }
  double area() const { return width * height; }
  double center_x() const { return left + 0.5 * width; }
  double center_y() const { return top + 0.5 * height; }
  // Bottom centre: where the person stands.
  double foot_x() const { return center_x(); }
  double foot_y() const { return bottom(); }
  // Top centre: the head.
  double head_x() const { return center_x(); }
  double head_y() const { return top; }

  friend bool operator==(const Box& a, const Box& b) {
    return a.left == b.left && a.top == b.top && a.width == b.width && a.height == b.height;
  }
};

// Area of the intersection of two boxes (0 when disjoint).
inline double IntersectionArea(const Box& a, const Box& b) {
  const double w = std::min(a.right(), b.right()) - std::max(a.left, b.left);
  const double h = std::min(a.bottom(), b.bottom()) - std::max(a.top, b.top);
  return (w > 0 && h > 0) ? w * h : 0.0;
}

// Intersection over union in [0, 1]; 0 when either box is empty.
inline double Iou(const Box& a, const Box& b) {
  const double inter = IntersectionArea(a, b);
  const double uni = a.area() + b.area() - inter;
  return uni > 0 ? inter / uni : 0.0;
}

// One detector output in one frame.
struct Detection {
  Box box;
  double score = 0;     // detector confidence, any scale (ACF scores run 0..120)
  int32_t class_id = -1;  // -1 when the detector gives none
};

}  // namespace moana::core

#endif  // MOANA_CORE_COMMON_TYPES_H_
