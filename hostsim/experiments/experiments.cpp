#include "experiments.hpp"

#include <sstream>

#include "report_kit.hpp"
#include "sensor_sweep.hpp"

namespace ilvs::sim {

TrackingOutcome outcomeOf(const RunResult& result, double duration_s) {
  TrackingOutcome o;
  o.lost = result.first_lost_s >= 0;
  if (o.lost) o.lost_at_s = result.first_lost_s;
  if (!o.lost) o.steady_state_px = steadyStateErrorPx(result, duration_s - 2.0);
  for (const RunSample& s : result.samples) {
    if (s.visible && s.error_rms_px < kConvergedPx) {
      o.first_below_5px_s = s.t_s;
      break;
    }
  }
  for (const RunSample& s : result.samples) {
    if (!s.frame) continue;
    o.first_features_s = s.t_s;
    break;
  }
  return o;
}

bool seenAtStart(const TrackingOutcome& outcome, const CameraSettings& camera) {
  return outcome.first_features_s >= 0 && outcome.first_features_s < camera.latency_s + 1.0 / camera.rate_hz;
}

bool tracksBetter(const TrackingOutcome& a, const TrackingOutcome& b) {
  if (a.lost != b.lost) return !a.lost;
  if (a.lost) return a.lost_at_s > b.lost_at_s;
  return a.steady_state_px < b.steady_state_px;
}

std::string describe(const TrackingOutcome& o) {
  if (o.lost) return fmt("tag lost at t = %.2f s", o.lost_at_s);
  return fmt("%.3f px", o.steady_state_px);
}

ExperimentReport runExperiments(const ModelView& model, const ExperimentOptions& options, std::ostream& progress) {
  Runner runner(model, options, progress);
  ExperimentReport report;
  std::ostringstream md;
  md << "# Results\n\n"
     << "Written by `ilvs-experiments` (the main job, README). Every number below comes from that run; "
     << "the simulation is deterministic, so the same command gives the same numbers.\n\n"
     << "Set-up: Simbody Panda at 1 kHz, belt 0 → 0.1 m/s in 1 s then constant, camera 1920 × 1080 at 30 Hz, "
     << "firmware core at 500 Hz "
     << (options.link.can_interface.empty()
             ? std::string("in-process behind the loopback CAN bus (the protocol's frames, lockstep)")
             : "as separate `ilvs-firmware --sync` processes over SocketCAN " + options.link.can_interface)
     << ", λ = 2 unless said. "
     << (options.quick ? "Reduced run (CI): ideal features."
         : options.ideal_features ? "Experiments 1–5 use the ideal projection of the corners (no detection noise)."
                                  : "Experiments 1–5 use rendered images and AprilTag detection.")
     << "\n\nModel: " << options.model_note << "\n\n"
     << "Steady-state error: mean RMS image error over the last 2 s. \"Tag lost\": the tag left the camera's "
     << "view (the firmware then stops on stale features).\n\n";
  if (!options.envelope_only) paperExperiments(runner, md, report);
  if (!options.quick && !options.envelope_only) monteCarloExperiment(runner, md);
  if (model.hasIlvsPlus() && (!options.quick || options.quick_envelope)) envelopeExperiment(runner, md, report);
  // Part of experiment 7 (its controllers), also under --envelope-only; not in the CI's reduced run, nor
  // with --envelope-case-ids (a look at a few named cases, which the sweeps are not).
  if (model.hasIlvsPlus() && !options.quick && options.sensor_sweeps && options.envelope_case_ids.empty())
    md << sensorSweeps(model, options, progress);
  report.markdown = md.str();
  return report;
}

}  // namespace ilvs::sim
