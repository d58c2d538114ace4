#include <algorithm>
#include <cmath>

#include "storage/track_store.h"

namespace moana::storage {

void TrackExtent::Extend(int64_t t_us, double x, double y) {
  if (point_count == 0) {
    first_us = last_us = t_us;
    first_x = last_x = min_x = max_x = x;
    first_y = last_y = min_y = max_y = y;
    point_count = 1;
    return;
  }
  const double step = std::hypot(x - last_x, y - last_y);
  path_length += step;
  if (t_us > last_us) max_speed = std::max(max_speed, step / ((t_us - last_us) / 1e6));
  last_us = t_us;
  last_x = x;
  last_y = y;
  min_x = std::min(min_x, x);
  max_x = std::max(max_x, x);
  min_y = std::min(min_y, y);
  max_y = std::max(max_y, y);
  ++point_count;
}

}  // namespace moana::storage
