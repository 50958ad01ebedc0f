#include "ilvs_plus.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <optional>
#include <ostream>
#include <set>
#include <sstream>

#include "compile.hpp"
#include "ilvs/gmr.hpp"

namespace ilvs::model_export {

namespace {

const char* const kPlusColumns =
    "time_s,demo,eps0,eps1,eps2,eps3,eps4,eps5,fast0,fast1,fast2,fast3,fast4,fast5,slow0,slow1,slow2,slow3,slow4,slow5,"
    "rho0,rho1,rho2,rho3,rho4,rho5,x0,x1,x2,x3,x4,x5,x6,x7,x8,x9,x10,x11,noise_px,latency_s,period_s";
constexpr const char* kFilterKeys[3] = {"fast_process_noise", "slow_process_noise", "measurement_variance"};

double (&filterField(IlvsPlusTablesT<double>& t, int which))[kTwistDim] {
  return which == 0 ? t.fast_process_noise : which == 1 ? t.slow_process_noise : t.measurement_variance;
}

double quantile(std::vector<double> values, double q) {
  std::sort(values.begin(), values.end());
  const double position = q * double(values.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(position));
  const auto hi = std::min(lo + 1, values.size() - 1);
  return values[lo] + (position - double(lo)) * (values[hi] - values[lo]);
}

// The samples whose demonstration's fold is (or is not) `fold`.
PlusSamples foldOf(const PlusSamples& all, const std::map<int, int>& fold_of_demo, int fold, bool keep) {
  PlusSamples out;
  out.metadata = all.metadata;
  out.filters = all.filters;
  for (const PlusSample& s : all.samples) {
    if ((fold_of_demo.at(s.demo) == fold) == keep) out.samples.push_back(s);
  }
  return out;
}

}  // namespace

TrainingSet paperTrainingSet(const PlusSamples& samples) {
  TrainingSet set;
  set.geometry = geometryOf(samples.metadata);
  set.joint.resize(static_cast<Eigen::Index>(samples.samples.size()), kJointDim);
  set.demo_of_row.reserve(samples.samples.size());
  Eigen::Index row = 0;
  for (const PlusSample& s : samples.samples) {
    set.joint.row(row).head<kTwistDim>() = s.epsilon.transpose();
    set.joint.row(row).tail<kTwistDim>() = s.rho.transpose();
    set.demo_of_row.push_back(s.demo);
    ++row;
  }
  return set;
}

double trustLabel(const PlusSample& s, const IlvsPlusTablesT<double>& filters) {
  double fast_error = 0, slow_error = 0;
  for (int i = 0; i < kTwistDim; ++i) {
    const double truth = -s.rho(i);  // d = −ρ*
    const double variance = filters.measurement_variance[i];
    fast_error += (s.fast(i) - truth) * (s.fast(i) - truth) / variance;
    slow_error += (s.slow(i) - truth) * (s.slow(i) - truth) / variance;
  }
  const double total = fast_error + slow_error;
  return total > 0 ? fast_error / total : 0.5;
}

std::vector<int> PlusSamples::demoIds() const {
  std::set<int> ids;
  for (const auto& s : samples) ids.insert(s.demo);
  return {ids.begin(), ids.end()};
}

PlusSamples parsePlusSamples(const std::string& text, const std::string& name) {
  PlusSamples out;
  detail::SampleTableSchema schema;
  schema.magic = kPlusSamplesMagic;
  schema.what = "ILVS+ samples";
  schema.columns = kPlusColumns;
  schema.extra_required = {kFilterKeys[0], kFilterKeys[1], kFilterKeys[2], "error_gain", "trust_input", "sensor_handling"};
  schema.extra_keys = ", fast_process_noise, slow_process_noise, measurement_variance, error_gain, trust_input, sensor_handling";
  schema.extra_key = [&out](const std::string& key, const std::string& value, const detail::LineError& where) {
    if (key == "sensor_handling") {  // "estimate_noise delay_update", each 0 or 1
      const auto v = detail::parseValues(value, 2, where, key);
      for (double flag : v) {
        if (flag != 0 && flag != 1) where.fail("sensor_handling: two flags, each 0 or 1 (estimate_noise delay_update)");
      }
      out.filters.estimate_noise = v[0];
      out.filters.delay_update = v[1];
      return true;
    }
    if (key == "trust_input") {
      if (value != "normalized" && value != "raw") where.fail("trust_input must be normalized or raw");
      out.filters.input_normalized = value == "normalized" ? 1 : 0;
      return true;
    }
    if (key == "error_gain") {
      out.filters.error_gain = detail::parseValues(value, 1, where, key)[0];
      if (!(out.filters.error_gain >= 0)) where.fail("error_gain must not be negative");
      return true;
    }
    for (int which = 0; which < 3; ++which) {
      if (key != kFilterKeys[which]) continue;
      const auto v = detail::parseValues(value, kTwistDim, where, key);
      for (int i = 0; i < kTwistDim; ++i) {
        if (!(v[static_cast<std::size_t>(i)] > 0)) where.fail(key + ": every value must be positive");
        filterField(out.filters, which)[i] = v[static_cast<std::size_t>(i)];
      }
      return true;
    }
    return false;
  };
  schema.row = [&out](const std::vector<double>& v) {
    PlusSample s;
    s.t_s = v[0];
    s.demo = static_cast<int>(v[1]);
    for (int i = 0; i < kTwistDim; ++i) {
      s.epsilon(i) = v[static_cast<std::size_t>(2 + i)];
      s.fast(i) = v[static_cast<std::size_t>(8 + i)];
      s.slow(i) = v[static_cast<std::size_t>(14 + i)];
      s.rho(i) = v[static_cast<std::size_t>(20 + i)];
    }
    for (int i = 0; i < kIlvsPlusInputDim; ++i) s.input(i) = v[static_cast<std::size_t>(26 + i)];
    s.noise_px = v[38];
    s.latency_s = v[39];
    s.period_s = v[40];
    out.samples.push_back(s);
  };
  out.metadata = detail::parseSampleTable(text, name, schema);
  return out;
}

PlusSamples readPlusSamples(const std::string& path) { return parsePlusSamples(readTextFile(path), path); }

std::string formatPlusSamples(const PlusSamples& samples) {
  std::ostringstream out;
  out.precision(10);
  out << kPlusSamplesMagic << "\n" << detail::formatMetadata(samples.metadata);
  IlvsPlusTablesT<double> filters = samples.filters;
  for (int which = 0; which < 3; ++which) {
    out << "# " << kFilterKeys[which] << ":";
    for (double v : filterField(filters, which)) out << " " << v;
    out << "\n";
  }
  out << "# error_gain: " << filters.error_gain << "\n";
  out << "# trust_input: " << (filters.input_normalized != 0 ? "normalized" : "raw") << "\n";
  out << "# sensor_handling: " << filters.estimate_noise << " " << filters.delay_update << "\n" << kPlusColumns << "\n";
  for (const PlusSample& s : samples.samples) {
    out << s.t_s << "," << s.demo;
    for (const Vector6d* v : {&s.epsilon, &s.fast, &s.slow, &s.rho}) {
      for (int i = 0; i < kTwistDim; ++i) out << "," << (*v)(i);
    }
    for (int i = 0; i < kIlvsPlusInputDim; ++i) out << "," << s.input(i);
    out << "," << s.noise_px << "," << s.latency_s << "," << s.period_s;
    out << "\n";
  }
  return out.str();
}

void writePlusSamples(const std::string& path, const PlusSamples& samples) {
  std::ofstream out(path, std::ios::binary);
  out << formatPlusSamples(samples);
  if (!out) throw FormatError(path + ": cannot write");
}

PlusSamples mergePlusSamples(const std::vector<PlusSamples>& parts) {
  if (parts.empty()) throw TrainingError("no ILVS+ samples to merge");
  PlusSamples out;
  out.metadata = parts.front().metadata;
  out.filters = parts.front().filters;
  int next_id = 0;
  for (const PlusSamples& part : parts) {
    for (int i = 0; i < kTwistDim; ++i) {
      if (part.filters.fast_process_noise[i] != out.filters.fast_process_noise[i] ||
          part.filters.slow_process_noise[i] != out.filters.slow_process_noise[i] ||
          part.filters.measurement_variance[i] != out.filters.measurement_variance[i] ||
          part.filters.error_gain != out.filters.error_gain ||
          part.filters.input_normalized != out.filters.input_normalized ||
          part.filters.estimate_noise != out.filters.estimate_noise || part.filters.delay_update != out.filters.delay_update) {
        throw TrainingError("ILVS+ samples recorded behind different filters cannot be trained together");
      }
    }
    if (!(part.metadata.desired_px - out.metadata.desired_px).isZero(1e-9) ||
        std::abs(part.metadata.depth_m - out.metadata.depth_m) > 1e-12) {
      throw TrainingError("ILVS+ samples of different geometries cannot be trained together");
    }
    std::map<int, int> renumbered;
    for (PlusSample s : part.samples) {
      auto [it, fresh] = renumbered.emplace(s.demo, next_id);
      if (fresh) ++next_id;
      s.demo = it->second;
      out.samples.push_back(s);
    }
  }
  return out;
}

SampleMatrix plusJoint(const PlusSamples& samples, std::vector<int>* demo_of_row) {
  SampleMatrix joint(static_cast<Eigen::Index>(samples.samples.size()), kPlusJointDim);
  if (demo_of_row != nullptr) demo_of_row->clear();
  Eigen::Index row = 0;
  for (const PlusSample& s : samples.samples) {
    joint.row(row).head<kIlvsPlusInputDim>() = s.input.transpose();  // x, as the law formed it
    joint(row, kIlvsPlusInputDim) = trustLabel(s, samples.filters);                // τ*
    if (demo_of_row != nullptr) demo_of_row->push_back(s.demo);
    ++row;
  }
  return joint;
}

IlvsPlusModel trainIlvsPlus(const PlusSamples& samples, int components, const PlusTrainOptions& options) {
  const SampleMatrix joint = plusJoint(samples);
  IlvsPlusModel model;
  model.scaling = fitScaling(joint, options.base.scale_floor_fraction);
  EmOptions em = options.base.em;
  em.components = components;
  const EmResult fit = fitGmm(standardize(joint, model.scaling), em);
  model.gmm = fit.gmm;
  model.tables = samples.filters;
  model.tables.fade_full_log_density = 1;  // set below, from the model's own density of its inputs
  model.tables.fade_zero_log_density = 0;
  const PlusPredictor predictor(model);
  std::vector<double> log_densities;
  log_densities.reserve(samples.samples.size());
  for (Eigen::Index r = 0; r < joint.rows(); ++r) {
    double log_density = 0;
    predictor.predict(joint.row(r).head<kIlvsPlusInputDim>().transpose(), &log_density);
    if (std::isfinite(log_density)) log_densities.push_back(log_density);
  }
  if (log_densities.empty()) throw TrainingError("ILVS+: no training input has a finite density under the fit");
  model.tables.fade_full_log_density = quantile(log_densities, options.fade_full_quantile);
  model.tables.fade_zero_log_density = model.tables.fade_full_log_density - options.fade_width;
  // The sensor it was trained on: the law's own estimates over the samples, 1st to 99th percentile.
  std::vector<double> noise, latency, period;
  for (const PlusSample& s : samples.samples) {
    noise.push_back(s.noise_px);
    latency.push_back(s.latency_s);
    if (s.period_s > 0) period.push_back(s.period_s);
  }
  const auto range = [](std::vector<double> v, double (&out)[2]) {
    if (v.empty()) {
      out[0] = 0;
      out[1] = 1e6;  // not seen: any
      return;
    }
    out[0] = quantile(v, 0.01);
    out[1] = quantile(v, 0.99);
  };
  range(noise, model.tables.sensor_noise_px);
  range(latency, model.tables.sensor_latency_s);
  range(period, model.tables.sensor_period_s);
  model.training = {
      {"components", components},
      {"samples", joint.rows()},
      {"demonstrations", samples.demoIds().size()},
      {"mean_log_likelihood", fit.mean_log_likelihood},
      {"iterations", fit.iterations},
      {"converged", fit.converged},
      {"seed", em.seed},
      {"restarts", em.restarts},
      {"reg_covar", em.reg_covar},
      {"tolerance", em.tolerance},
      {"scale_floor_fraction", options.base.scale_floor_fraction},
      {"fade", {{"full_quantile", options.fade_full_quantile}, {"width_nats", options.fade_width}}},
  };
  return model;
}

PlusPredictor::PlusPredictor(const IlvsPlusModel& model) { addPlusTables(model, data_); }

double PlusPredictor::predict(const Eigen::Matrix<double, kIlvsPlusInputDim, 1>& x, double* log_density) const {
  const GmrViewT<double, kIlvsPlusInputDim, kIlvsPlusOutputDim> view{&data_.plus_scaling, data_.plus_components.data(),
                                                                     static_cast<int>(data_.plus_components.size())};
  Eigen::Matrix<double, kIlvsPlusOutputDim, 1> trust;
  double density = -std::numeric_limits<double>::infinity();
  if (evaluateGmr(view, x, trust, &density) != GmrStatus::kOk) trust.setConstant(std::numeric_limits<double>::quiet_NaN());
  if (log_density != nullptr) *log_density = density;
  return trust(0);
}

double plusPredictionRmse(const IlvsPlusModel& model, const PlusSamples& samples) {
  const PlusPredictor predictor(model);
  const SampleMatrix joint = plusJoint(samples);
  double sum = 0;
  for (Eigen::Index r = 0; r < joint.rows(); ++r) {
    const double error = predictor.predict(joint.row(r).head<kIlvsPlusInputDim>().transpose()) - joint(r, kIlvsPlusInputDim);
    sum += error * error;
  }
  return std::sqrt(sum / double(joint.rows()));
}

Selection selectPlusComponents(const PlusSamples& samples, int k_min, int k_max, const PlusTrainOptions& options,
                               std::ostream* log, IlvsPlusModel* chosen_model) {
  const std::vector<int> demos = samples.demoIds();
  const int folds = std::min<int>(options.folds, static_cast<int>(demos.size()));
  if (folds < 2) throw TrainingError("choosing K for ILVS+ needs at least 2 demonstrations");
  if (k_min < 1 || k_max < k_min) throw TrainingError("the K grid must satisfy 1 <= min <= max");
  const std::map<int, int> fold_of_demo = detail::foldOfDemo(demos, folds);
  Selection selection;
  std::map<int, IlvsPlusModel> full_fits;  // by K
  for (int k = k_min; k <= k_max; ++k) {
    SelectionRow row;
    row.components = k;
    detail::addGridRow(
        row, "ILVS+ ", std::to_string(folds) + "-fold RMSE of the trust",
        [&](SelectionRow& r) {
          // The folds' fits and the full one are independent: spread over the cores, summed in
          // fold order (the same figures as one after another).
          std::vector<double> fold_error(static_cast<std::size_t>(folds));
          std::optional<IlvsPlusModel> full;
          detail::forEachInParallel(static_cast<std::size_t>(folds) + 1, [&](std::size_t f) {
            if (f == static_cast<std::size_t>(folds)) {
              full = trainIlvsPlus(samples, k, options);
              return;
            }
            const int fold = static_cast<int>(f);
            const IlvsPlusModel model = trainIlvsPlus(foldOf(samples, fold_of_demo, fold, false), k, options);
            fold_error[f] = plusPredictionRmse(model, foldOf(samples, fold_of_demo, fold, true));
          });
          double error_sum = 0;
          for (double e : fold_error) error_sum += e;
          r.lodo_rmse = error_sum / folds;
          r.mean_log_likelihood = full->training["mean_log_likelihood"].get<double>();
          r.bic = bic(full->gmm, standardize(plusJoint(samples), full->scaling));
          full_fits.emplace(k, std::move(*full));
        },
        selection, log);
  }
  if (selection.chosen == 0) throw TrainingError("no K in the grid could be fitted to the ILVS+ samples");
  if (chosen_model != nullptr) *chosen_model = full_fits.at(selection.chosen);
  return selection;
}

}  // namespace ilvs::model_export
