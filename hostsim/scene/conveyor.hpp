// The conveyor: the box (and the tag on its top) moves along a straight path, its speed ramping
// linearly from 0 to `speed_mps` over `ramp_s`, then constant; speed changes then ramp it linearly
// to another speed (a step, a stop and a restart, a slow ramp); optional sudden displacements
// (the paper's "suddenly move the target object") shift it at given times.
#pragma once

#include <vector>

#include <Eigen/Core>

namespace ilvs::sim {

struct SuddenDisplacement {
  double time_s = 0;
  Eigen::Vector3d offset_m = Eigen::Vector3d::Zero();  // world
};

// From `time_s` the speed ramps linearly from what it was to `speed_mps` over `ramp_s` (0: a step).
struct SpeedChange {
  double time_s = 0;
  double speed_mps = 0;
  double ramp_s = 0;
};

struct ConveyorProfile {
  double speed_mps = 0.1;
  double ramp_s = 1.0;
  Eigen::Vector3d direction = Eigen::Vector3d::UnitX();  // world, unit length
  Eigen::Vector3d start_m = Eigen::Vector3d::Zero();     // tag centre at t = 0, world
  std::vector<SpeedChange> speed_changes;                // in time order, each after the previous ramp began
  std::vector<SuddenDisplacement> displacements;

  double speedAt(double t_s) const;
  double distanceAt(double t_s) const;                // travelled along `direction` since t = 0 [m]
  Eigen::Vector3d tagCentreAt(double t_s) const;      // world, displacements included
  Eigen::Vector3d tagVelocityAt(double t_s) const;    // world (displacements are instantaneous)
};

}  // namespace ilvs::sim
