#include "conveyor.hpp"

#include <algorithm>

namespace ilvs::sim {

namespace {
// A linear ramp from speed a (at t0) to speed b (at t0 + ramp): its speed and the distance it
// covered by time t (t ≥ t0), held at b after the ramp.
struct Ramp {
  double t0, ramp, a, b;
  double speed(double t) const { return ramp > 0 && t < t0 + ramp ? a + (b - a) * (t - t0) / ramp : b; }
  double distance(double t) const {
    const double in_ramp = std::min(t - t0, std::max(ramp, 0.0));
    return a * in_ramp + 0.5 * (speed(t0 + in_ramp) - a) * in_ramp + b * (t - t0 - in_ramp);
  }
};
}  // namespace

// The profile is a chain of ramps: 0 → speed_mps from t = 0, then each speed change from the speed
// the belt had at its time. A change's ramp is cut short by the next change.
double ConveyorProfile::speedAt(double t_s) const {
  if (t_s <= 0) return 0;
  Ramp ramp{0, ramp_s, 0, speed_mps};
  for (const SpeedChange& c : speed_changes) {
    if (t_s < c.time_s) break;
    ramp = Ramp{c.time_s, c.ramp_s, ramp.speed(c.time_s), c.speed_mps};
  }
  return ramp.speed(t_s);
}

double ConveyorProfile::distanceAt(double t_s) const {
  if (t_s <= 0) return 0;
  Ramp ramp{0, ramp_s, 0, speed_mps};
  double before = 0;  // covered before the current ramp began
  for (const SpeedChange& c : speed_changes) {
    if (t_s < c.time_s) break;
    before += ramp.distance(c.time_s);
    ramp = Ramp{c.time_s, c.ramp_s, ramp.speed(c.time_s), c.speed_mps};
  }
  return before + ramp.distance(t_s);
}

Eigen::Vector3d ConveyorProfile::tagCentreAt(double t_s) const {
  Eigen::Vector3d p = start_m + direction * distanceAt(t_s);
  for (const SuddenDisplacement& d : displacements) {
    if (t_s >= d.time_s) p += d.offset_m;
  }
  return p;
}

Eigen::Vector3d ConveyorProfile::tagVelocityAt(double t_s) const { return direction * speedAt(t_s); }

}  // namespace ilvs::sim
