#include "sensor_sweep.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <ostream>
#include <sstream>
#include <stdexcept>
#include <tuple>

#include "envelope.hpp"
#include "parallel.hpp"
#include "report_kit.hpp"

namespace ilvs::sim {

namespace {

constexpr double kInfinity = std::numeric_limits<double>::infinity();
// The cases' own noise seeds (envelope.cpp: seed × 1000 + id): fixed, and shared by every
// controller and level of a start, so that a curve's points differ by the level alone.
constexpr std::uint64_t kSweepSeed = 23;

// What the camera delivers in one run: both sweeps are made of these.
struct CameraSetting {
  double noise_px = 0, latency_s = 0;
  bool operator==(const CameraSetting& o) const { return noise_px == o.noise_px && latency_s == o.latency_s; }
};

std::size_t settingIndex(std::vector<CameraSetting>& settings, const CameraSetting& s) {
  const auto it = std::find(settings.begin(), settings.end(), s);
  if (it != settings.end()) return static_cast<std::size_t>(it - settings.begin());
  settings.push_back(s);
  return settings.size() - 1;
}

TrackingOutcome runOne(const Scenario& start, ControllerKind kind, const CameraSetting& camera, const ModelView& model,
                       const ExperimentOptions& options) {
  Scenario sc = start;
  sc.controller.kind = kind;
  sc.camera.pixel_noise_px = camera.noise_px;
  sc.camera.latency_s = camera.latency_s;
  sc.stop_when_lost = true;  // a lost run's outcome is known then
  ArmScene scene(sc, model, options.urdf_path);
  const RunResult result = runOverLink(scene, sc, model, options.link, sc.q0);
  return outcomeOf(result, sc.duration_s);
}

std::string signedCm(double m) { return fmt("%+.1f", m * 100); }

std::string startText(const SweepStart& s) {
  return "(" + signedCm(s.lateral_x_m) + ", " + signedCm(s.lateral_y_m) + ") cm, yaw " + fmt("%+.0f°", s.yaw_deg);
}

std::string levelText(double level, bool latency) { return latency ? fmt("%.0f ms", level) : fmt("%g px", level); }

std::string cell(const SweepPoint& p) {
  if (!std::isfinite(p.median_px)) return "failed";
  const std::string value = fmt(p.median_px < 10 ? "%.3f" : "%.1f", p.median_px);
  return p.failed > 0 ? value + " (" + std::to_string(p.failed) + " lost)" : value;
}

std::string csvQuoted(const std::string& text) {
  std::string out = "\"";
  for (const char ch : text) out += ch == '"' ? std::string("\"\"") : std::string(1, ch);
  return out + "\"";
}

void writeSweepCsv(const std::string& path, const SensorSweepResult& r, const SweepTable& table) {
  std::ofstream out(path);
  out << "controller,speed_mps,level,median_px,failed,starts\n";
  for (std::size_t c = 0; c < r.controllers.size(); ++c) {
    for (std::size_t s = 0; s < r.speeds_mps.size(); ++s) {
      for (std::size_t l = 0; l < table.levels.size(); ++l) {
        const SweepPoint& p = table.points[c][s][l];
        out << csvQuoted(r.controllers[c].name) << ',' << fmt("%.3f", r.speeds_mps[s]) << ',' << fmt("%g", table.levels[l])
            << ',' << (std::isfinite(p.median_px) ? fmt("%.6g", p.median_px) : std::string("inf")) << ',' << p.failed << ','
            << p.starts << '\n';
      }
    }
  }
  if (!out) throw std::runtime_error(path + ": cannot write");
}

// Writes the table's CSV and draws its PNG; the line the report shows for it (the image, or why not).
std::string figure(const SensorSweepResult& r, const SweepTable& table, const std::string& name, const std::string& title,
                   bool log_x, const ExperimentOptions& options, std::ostream& progress) {
  namespace fs = std::filesystem;
  // The data goes to the logs folder; without one, to a temporary file, removed once plotted.
  const bool keep_csv = !options.logs_dir.empty();
  if (!keep_csv && options.figures_dir.empty()) return "";
  const std::string unique = std::to_string(std::chrono::steady_clock::now().time_since_epoch().count());
  const fs::path csv = keep_csv ? fs::path(options.logs_dir) / (name + ".csv")
                                : fs::temp_directory_path() / (name + "_" + unique + ".csv");
  writeSweepCsv(csv.string(), r, table);
  if (options.figures_dir.empty()) return "";
  std::string drawn;
  if (options.plot_script.empty()) {
    progress << "  (no plot script: " << name << " not drawn)\n";
    drawn = "(figure not drawn: no plot script)\n\n";
  } else {
    const fs::path script = fs::path(options.plot_script).parent_path() / "plot_sweep.py";
    const std::string png = (fs::path(options.figures_dir) / (name + ".png")).string();
    const std::string command = "/usr/bin/python3 '" + script.string() + "' '" + csv.string() + "' -o '" + png +
                                "' --xlabel '" + table.what + "' --title '" + title + "'" + (log_x ? " --logx" : "") +
                                " > /dev/null";
    if (std::system(command.c_str()) == 0) {
      drawn = "![" + title + "](results/" + name + ".png)\n\n";
    } else {
      progress << "  (plotting " << name << " failed)\n";
      drawn = "(figure " + name + ".png: plotting failed)\n\n";
    }
  }
  if (!keep_csv) fs::remove(csv);
  return drawn;
}

void table(std::ostream& md, const SensorSweepResult& r, const SweepTable& t, bool latency) {
  md << "| controller | belt |";
  for (const double level : t.levels) md << ' ' << levelText(level, latency) << " |";
  md << "\n|---|---|";
  for (std::size_t l = 0; l < t.levels.size(); ++l) md << "---:|";
  md << '\n';
  for (std::size_t c = 0; c < r.controllers.size(); ++c) {
    for (std::size_t s = 0; s < r.speeds_mps.size(); ++s) {
      md << "| " << r.controllers[c].name << " | " << fmt("%.2f m/s", r.speeds_mps[s]) << " |";
      for (const SweepPoint& p : t.points[c][s]) md << ' ' << cell(p) << " |";
      md << '\n';
    }
  }
  md << '\n';
}

}  // namespace

std::vector<SweepController> experiment7Controllers(bool visp) {
  std::vector<SweepController> rows = {{"oracle (eq. 3)", ControllerKind::kOracle},
                                       {"ILVS+", ControllerKind::kIlvsPlus},
                                       {"Kalman feedforward", ControllerKind::kKalman},
                                       {"ILVS (paper)", ControllerKind::kIlvs},
                                       {"PI (k_i = 1)", ControllerKind::kIntegral}};
  if (visp) rows.push_back({"ViSP (vpServo, adaptive gain)", ControllerKind::kVisp});
  return rows;
}

double sweepMedianPx(std::vector<double> errors_px) {
  if (errors_px.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(errors_px.begin(), errors_px.end());
  const std::size_t n = errors_px.size();
  if (n % 2 == 1) return errors_px[n / 2];
  const double a = errors_px[n / 2 - 1], b = errors_px[n / 2];
  return std::isfinite(a) && std::isfinite(b) ? (a + b) / 2 : kInfinity;  // not percentile(): 0 × ∞
}

SensorSweepResult runSensorSweeps(const ModelView& model, const ExperimentOptions& options,
                                  const SensorSweepOptions& sweep, std::ostream& progress) {
  const auto began = std::chrono::steady_clock::now();
  if (sweep.speeds_mps.empty() || sweep.starts.empty()) throw std::invalid_argument("sensor sweeps: no belt speed or no start");
  SensorSweepResult r;
  r.controllers = sweep.controllers.empty() ? experiment7Controllers(options.visp) : sweep.controllers;
  r.speeds_mps = sweep.speeds_mps;
  r.starts = sweep.starts;
  r.latency_sweep_noise_px = sweep.noise_of_latency_sweep_px;
  r.noise.what = "corner noise σ [px]";
  r.latency.what = "camera latency [ms]";

  // The camera settings to run, each once: the noise sweep's 0.3 px without latency is the latency
  // sweep's 0 ms.
  std::vector<CameraSetting> settings;
  std::vector<std::size_t> noise_setting, latency_setting;
  if (sweep.noise_sweep) {
    r.noise.levels = sweep.noise_px;
    for (const double n : sweep.noise_px) noise_setting.push_back(settingIndex(settings, {n, 0.0}));
  }
  if (sweep.latency_sweep) {
    r.latency.levels = sweep.latency_ms;
    for (const double ms : sweep.latency_ms)
      latency_setting.push_back(settingIndex(settings, {sweep.noise_of_latency_sweep_px, ms / 1000.0}));
  }

  // The starts, one envelope case per belt speed and start (q0 solved once for all its runs).
  Scenario base = readScenario(options.scenario_dir + "/similar_start.toml");
  base.camera.source = FeatureSource::kIdeal;
  base.camera.rate_hz = 30;
  base.camera.latency_s = 0;
  EnvelopeOptions envelope;
  envelope.seed = kSweepSeed;
  std::vector<EnvelopeCase> cases;  // [speed × starts + start]
  for (std::size_t s = 0; s < r.speeds_mps.size(); ++s) {
    for (std::size_t k = 0; k < r.starts.size(); ++k) {
      EnvelopeCase c;
      c.id = static_cast<int>(s * r.starts.size() + k);
      c.profile = SpeedProfile::kConstant;
      c.speed_mps = r.speeds_mps[s];
      c.lateral_x_m = r.starts[k].lateral_x_m;
      c.lateral_y_m = r.starts[k].lateral_y_m;
      c.yaw_deg = r.starts[k].yaw_deg;
      cases.push_back(envelopeCase(base, model.geometry->depth_m, options.urdf_path, c, envelope));
    }
    r.duration_s.push_back(cases.back().scenario.duration_s);
  }

  using Task = std::tuple<std::size_t, std::size_t, std::size_t>;  // (controller, case, setting)
  std::vector<Task> tasks;
  for (std::size_t c = 0; c < r.controllers.size(); ++c)
    for (std::size_t i = 0; i < cases.size(); ++i)
      for (std::size_t v = 0; v < settings.size(); ++v) tasks.emplace_back(c, i, v);
  progress << "Experiment 7, sensor sweeps: " << tasks.size() << " runs (" << r.controllers.size() << " controllers × "
           << r.speeds_mps.size() << " belt speeds × " << r.starts.size() << " starts × " << settings.size()
           << " camera settings)\n"
           << std::flush;
  std::vector<TrackingOutcome> outcomes(tasks.size());
  const unsigned threads = options.link.can_interface.empty() ? 0u : 1u;  // as experiment 7: one firmware process at a time
  runParallel(
      tasks.size(),
      [&](std::size_t t) {
        const auto [c, i, v] = tasks[t];
        outcomes[t] = runOne(cases[i].scenario, r.controllers[c].kind, settings[v], model, options);
      },
      &progress, "sensor sweeps", threads, 20.0);
  r.runs = static_cast<int>(tasks.size());

  auto point = [&](std::size_t c, std::size_t s, std::size_t v) {
    SweepPoint p;
    std::vector<double> errors;
    for (std::size_t k = 0; k < r.starts.size(); ++k) {
      const std::size_t i = s * r.starts.size() + k;
      const TrackingOutcome& o = outcomes[(c * cases.size() + i) * settings.size() + v];
      errors.push_back(o.lost ? kInfinity : o.steady_state_px);
      p.failed += o.lost;
    }
    p.starts = static_cast<int>(errors.size());
    p.median_px = sweepMedianPx(errors);
    return p;
  };
  auto fill = [&](SweepTable& t, const std::vector<std::size_t>& setting_of_level) {
    t.points.assign(r.controllers.size(), std::vector<std::vector<SweepPoint>>(r.speeds_mps.size()));
    for (std::size_t c = 0; c < r.controllers.size(); ++c)
      for (std::size_t s = 0; s < r.speeds_mps.size(); ++s)
        for (const std::size_t v : setting_of_level) t.points[c][s].push_back(point(c, s, v));
  };
  fill(r.noise, noise_setting);
  fill(r.latency, latency_setting);
  r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - began).count();
  progress << "  sensor sweeps: " << r.runs << " runs in " << fmt("%.1f", r.wall_s) << " s\n" << std::flush;
  return r;
}

std::string sensorSweepMarkdown(const SensorSweepResult& r, const ExperimentOptions& options, std::ostream& progress) {
  std::ostringstream md;
  md << "### Sensor: error against corner noise and latency\n\n"
     << "Experiment 7's controllers on the ideal projection at 30 Hz, the belt constant at ";
  for (std::size_t s = 0; s < r.speeds_mps.size(); ++s)
    md << (s == 0 ? "" : s + 1 == r.speeds_mps.size() ? " and " : ", ") << fmt("%.2f", r.speeds_mps[s]);
  md << " m/s after its 1 s start ramp, from " << r.starts.size()
     << " fixed starts (the camera at Z* above the tag's centre, offset and turned about its optical axis from the "
        "demonstrated pose): ";
  for (std::size_t k = 0; k < r.starts.size(); ++k) md << (k == 0 ? "" : "; ") << startText(r.starts[k]);
  md << ". Each run ends as experiment 7's, after 1 m of travel or 10 s (";
  for (std::size_t s = 0; s < r.speeds_mps.size(); ++s)
    md << (s == 0 ? "" : ", ") << fmt("%.1f s at ", r.duration_s[s]) << fmt("%.2f m/s", r.speeds_mps[s]);
  md << "), or when the tag is lost. A point is the median "
        "over the starts of the steady-state error (RMS over the last 2 s); a run that loses the tag counts as an "
        "infinite error, so a point is *failed* when the median start lost it (a cross in the shaded band at the top "
        "of its panel), and \"(n lost)\" counts the starts lost at a point that is not. Noise: Gaussian σ per corner "
        "coordinate, no latency; latency: capture to features at the controller, "
     << fmt("%g", r.latency_sweep_noise_px) << " px noise. " << r.runs
     << " runs (a setting both sweeps share is run once).\n\n";
  if (options.figures_dir.empty()) md << "(Figures not drawn: no figures folder given.)\n\n";

  auto section = [&](const SweepTable& t, const char* name, const std::string& title, bool log_x, bool latency) {
    if (t.levels.empty()) return;
    md << figure(r, t, name, title, log_x, options, progress) << "Steady-state error [px] against the "
       << (latency ? "camera's latency" : "corner noise") << ":\n\n";
    table(md, r, t, latency);
  };
  section(r.noise, "sweep_noise", "Steady-state error against corner noise (no latency)", true, false);
  section(r.latency, "sweep_latency",
          "Steady-state error against camera latency (" + fmt("%g", r.latency_sweep_noise_px) + " px noise)", false, true);
  return md.str();
}

std::string sensorSweeps(const ModelView& model, const ExperimentOptions& options, std::ostream& progress) {
  SensorSweepOptions sweep;
  if (options.envelope_rows > 0) {
    // As experiment 7's table: its first rows only, never fewer than oracle, ILVS+ and Kalman.
    sweep.controllers = experiment7Controllers(options.visp);
    const std::size_t rows = std::max<std::size_t>(3, static_cast<std::size_t>(options.envelope_rows));
    if (rows < sweep.controllers.size()) sweep.controllers.resize(rows);
  }
  const SensorSweepResult result = runSensorSweeps(model, options, sweep, progress);
  return sensorSweepMarkdown(result, options, progress);
}

}  // namespace ilvs::sim
