#include "conveyor.hpp"

#include <algorithm>

namespace ilvs::sim {

double ConveyorProfile::speedAt(double t_s) const {
  if (t_s <= 0) return 0;
  return ramp_s > 0 ? speed_mps * std::min(1.0, t_s / ramp_s) : speed_mps;
}

double ConveyorProfile::distanceAt(double t_s) const {
  if (t_s <= 0) return 0;
  if (ramp_s <= 0) return speed_mps * t_s;
  if (t_s < ramp_s) return 0.5 * speed_mps * t_s * t_s / ramp_s;  // ∫ v t/T dt
  return 0.5 * speed_mps * ramp_s + speed_mps * (t_s - ramp_s);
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
