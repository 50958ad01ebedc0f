// ilvs-export: demonstrations → GMM → firmware tables.
//
//   ilvs-export select  DEMOS.csv                 grid search of K (LODO error, BIC beside it)
//   ilvs-export train   DEMOS.csv -o MODEL.json   fit the GMM (K given, or chosen by select); DEMOS.csv
//                                                 may also be ILVS+ samples (their ε, ρ*)
//   ilvs-export compile MODEL.json -o TABLES.hpp  constexpr tables for the firmware
//   ilvs-export check   MODEL.json                validate the model as the firmware will
//   ilvs-export info    MODEL.json                what is in a model file
//   ilvs-export training-set DEMOS.csv -o T.csv   the standardized training set, to train elsewhere
//   ilvs-export train-plus SAMPLES.csv... --base MODEL.json -o OUT.json
//                                                 ILVS+'s GMM on samples of its filters (DAgger rounds
//                                                 together), added to a model file
#include <cstdio>
#include <fstream>
#include <iostream>
#include <optional>
#include <set>
#include <sstream>
#include <string>

#include <CLI/CLI.hpp>

#include "compile.hpp"
#include "ilvs_plus.hpp"
#include "model_file.hpp"
#include "model_selection.hpp"
#include "training_set.hpp"

namespace mx = ilvs::model_export;

namespace {

struct EmFlags {
  const mx::TrainOptions defaults{};
  std::uint64_t seed = defaults.em.seed;
  int restarts = defaults.em.restarts;
  double reg_covar = defaults.em.reg_covar;
  double tolerance = defaults.em.tolerance;
  int max_iterations = defaults.em.max_iterations;
  double scale_floor = defaults.scale_floor_fraction;

  void add(CLI::App& app) {
    app.add_option("--seed", seed, "random seed (k-means++ initialization)")->capture_default_str();
    app.add_option("--restarts", restarts, "k-means++ restarts; the best likelihood wins")->check(CLI::Range(1, 100))->capture_default_str();
    app.add_option("--reg-covar", reg_covar, "covariance floor relative to the data scale")->check(CLI::PositiveNumber)->capture_default_str();
    app.add_option("--tolerance", tolerance, "stop when the mean log-likelihood changes less")->check(CLI::PositiveNumber)->capture_default_str();
    app.add_option("--max-iterations", max_iterations, "EM iterations per restart")->check(CLI::Range(1, 100000))->capture_default_str();
    app.add_option("--scale-floor", scale_floor, "floor of each dimension's scale, as a fraction of the largest in its group (eps or rho)")
        ->check(CLI::Range(0.0, 1.0))->capture_default_str();
  }
  mx::TrainOptions options(bool verbose) const {
    mx::TrainOptions o;
    o.em.seed = seed;
    o.em.restarts = restarts;
    o.em.reg_covar = reg_covar;
    o.em.tolerance = tolerance;
    o.em.max_iterations = max_iterations;
    o.scale_floor_fraction = scale_floor;
    if (verbose) {
      o.em.progress = [](const mx::EmProgress& p) {
        if (p.iteration % 25 == 0) {
          std::fprintf(stderr, "  restart %d/%d, iteration %d: mean log-likelihood %.5f\n", p.restart + 1, p.restarts,
                       p.iteration, p.mean_log_likelihood);
        }
      };
    }
    return o;
  }
};

void writeText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
  if (!out) throw mx::FormatError(path + ": cannot write");
}

std::string compiledHeaderName(const std::string& name) {
  for (char c : name) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_')) {
      throw mx::FormatError("--name must be a C++ identifier: '" + name + "'");
    }
  }
  if (name.empty() || std::isdigit(static_cast<unsigned char>(name[0]))) {
    throw mx::FormatError("--name must be a C++ identifier: '" + name + "'");
  }
  return name;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"ilvs-export: train a GMM on oracle demonstrations and export it into the firmware's tables"};
  app.require_subcommand(1);

  std::string demos_path, model_path, output_path, selection_path, header_path, name = "default_model";
  std::string components_text = "auto";
  int k_min = 1, k_max = 15, folds = 0;
  std::uint32_t model_version = 1;
  bool quiet = false;
  EmFlags em;

  CLI::App* select = app.add_subcommand("select", "choose K by leave-one-demonstration-out GMR error (BIC printed beside it)");
  select->add_option("demonstrations", demos_path, "demonstration file, or ILVS+ samples (docs/model_export.md)")->required()->check(CLI::ExistingFile);
  select->add_option("--min-k", k_min, "smallest K of the grid")->check(CLI::Range(1, 32))->capture_default_str();
  select->add_option("--max-k", k_max, "largest K of the grid")->check(CLI::Range(1, 32))->capture_default_str();
  select->add_option("--folds", folds, "hold out this many folds of whole demonstrations (0: one demonstration at a time)")
      ->check(CLI::Range(0, 1000))->capture_default_str();
  select->add_option("--json", selection_path, "also write the table and the chosen K as JSON");
  em.add(*select);

  CLI::App* train = app.add_subcommand("train", "fit the GMM on the training set of paper eq. 7 and write a model file");
  train->add_option("demonstrations", demos_path, "demonstration file, or ILVS+ samples (docs/model_export.md)")->required()->check(CLI::ExistingFile);
  train->add_option("-o,--output", output_path, "model file to write (JSON)")->required();
  train->add_option("-k,--components", components_text, "K, or 'auto' to run select first")->capture_default_str();
  train->add_option("--min-k", k_min, "smallest K for 'auto'")->check(CLI::Range(1, 32))->capture_default_str();
  train->add_option("--max-k", k_max, "largest K for 'auto'")->check(CLI::Range(1, 32))->capture_default_str();
  train->add_option("--folds", folds, "for 'auto': see select --folds")->check(CLI::Range(0, 1000))->capture_default_str();
  train->add_option("--model-version", model_version, "version number carried into the tables")->capture_default_str();
  train->add_flag("-q,--quiet", quiet, "no progress output");
  em.add(*train);

  CLI::App* compile = app.add_subcommand("compile", "write the C++ header of constexpr tables for the firmware");
  compile->add_option("model", model_path, "model file (JSON)")->required()->check(CLI::ExistingFile);
  compile->add_option("-o,--output", output_path, "header to write")->required();
  compile->add_option("--name", name, "namespace ilvs::generated::<name>")->capture_default_str();

  CLI::App* check = app.add_subcommand("check", "validate a model file as the firmware will (tables, CRC)");
  check->add_option("model", model_path, "model file (JSON)")->required()->check(CLI::ExistingFile);
  check->add_option("--header", header_path, "also check that this header is what compile writes for the model");
  check->add_option("--name", name, "namespace of that header")->capture_default_str();

  std::string check_demos_path;
  check->add_option("--demos", check_demos_path, "also score the model on these demonstrations (mean log-likelihood, RMSE of rho)")
      ->check(CLI::ExistingFile);

  CLI::App* info = app.add_subcommand("info", "print what a model file holds");
  info->add_option("model", model_path, "model file (JSON)")->required()->check(CLI::ExistingFile);

  std::string scaling_path;
  double set_scale_floor = mx::TrainOptions{}.scale_floor_fraction;
  CLI::App* training_set = app.add_subcommand(
      "training-set", "write the training set of paper eq. 7, standardized, to train a GMM elsewhere (scikit-learn, gmr)");
  training_set->add_option("demonstrations", demos_path, "demonstration file")->required()->check(CLI::ExistingFile);
  training_set->add_option("-o,--output", output_path, "CSV to write: one row per sample, eps (6) then rho (6), standardized")->required();
  training_set->add_option("--scaling", scaling_path, "JSON to write with the scaling and the metadata (default: OUTPUT.scaling.json)");
  training_set->add_option("--scale-floor", set_scale_floor, "see train --scale-floor")->check(CLI::Range(0.0, 1.0))->capture_default_str();

  std::vector<std::string> plus_paths;
  std::string base_path;
  int plus_k_max = 4;
  mx::PlusTrainOptions plus_defaults;
  CLI::App* train_plus = app.add_subcommand(
      "train-plus", "fit ILVS+'s GMM of its trust tau(eps, Delta) on samples of its filters and add it to a model file (docs/model_export.md)");
  train_plus->add_option("samples", plus_paths, "ILVS+ sample files (several: DAgger rounds, trained together)")
      ->required()->check(CLI::ExistingFile);
  train_plus->add_option("--base", base_path, "model file the ILVS+ part is added to (its paper GMM and geometry stay)")
      ->required()->check(CLI::ExistingFile);
  train_plus->add_option("-o,--output", output_path, "model file to write (JSON)")->required();
  train_plus->add_option("-k,--components", components_text, "K, or 'auto': the lowest fold error in 1..--max-k")->capture_default_str();
  train_plus->add_option("--max-k", plus_k_max, "largest K for 'auto' (the Cortex-M7 step budget holds about 4)")
      ->check(CLI::Range(1, 32))->capture_default_str();
  train_plus->add_option("--folds", plus_defaults.folds, "folds of whole demonstrations for 'auto'")->check(CLI::Range(2, 100))->capture_default_str();
  train_plus->add_option("--fade-quantile", plus_defaults.fade_full_quantile, "full weight from this quantile of the training inputs' log-density")
      ->check(CLI::Range(0.0, 1.0))->capture_default_str();
  train_plus->add_option("--fade-width", plus_defaults.fade_width, "zero weight this many nats below it")->check(CLI::PositiveNumber)->capture_default_str();
  train_plus->add_flag("-q,--quiet", quiet, "no progress output");
  em.add(*train_plus);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;  // usage errors: CLI11's message, status 2
  }

  try {
    if (select->parsed() || train->parsed()) {
      if (k_max < k_min) throw mx::TrainingError("--max-k must not be below --min-k");
      // Demonstrations (the paper's eq. 6), or ILVS+ samples (their ε and ρ*: the paper's GMM on envelope runs).
      const std::string text = mx::readTextFile(demos_path);
      const bool plus_samples = text.rfind(mx::kPlusSamplesMagic, 0) == 0;
      mx::TrainingSet set;
      std::string source;
      if (plus_samples) {
        const mx::PlusSamples samples = mx::parsePlusSamples(text, demos_path);
        set = mx::paperTrainingSet(samples);
        source = samples.metadata.source;
      } else {
        const mx::Demonstrations demos = mx::parseDemonstrations(text, demos_path);
        set = mx::buildTrainingSet(demos);
        source = demos.metadata.source;
      }
      std::fprintf(stderr, "%s: %lld samples in %zu demonstrations%s\n", demos_path.c_str(),
                   static_cast<long long>(set.joint.rows()),
                   std::set<int>(set.demo_of_row.begin(), set.demo_of_row.end()).size(),
                   plus_samples ? " (ILVS+ samples: their epsilon and rho*)" : "");
      const mx::TrainOptions options = em.options(train->parsed() && !quiet);
      nlohmann::json selection_json;
      int components = 0;
      if (select->parsed() || components_text == "auto") {
        const mx::Selection selection =
            mx::selectComponents(set, k_min, k_max, options, quiet ? nullptr : &std::cerr, folds);
        std::printf("%s", mx::formatSelectionTable(selection).c_str());
        std::printf("chosen K = %d (lowest %s error)\n", selection.chosen,
                    folds == 0 ? "leave-one-demonstration-out" : (std::to_string(folds) + "-fold").c_str());
        selection_json = mx::toJson(selection);
        components = selection.chosen;
        if (select->parsed()) {
          if (!selection_path.empty()) writeText(selection_path, selection_json.dump(1) + "\n");
          return 0;
        }
      } else {
        std::size_t used = 0;
        try {
          components = std::stoi(components_text, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (used != components_text.size() || components < 1 || components > ilvs::kGmrMaxComponents) {
          throw mx::TrainingError("--components must be 'auto' or a whole number in 1.." +
                                  std::to_string(ilvs::kGmrMaxComponents));
        }
      }
      mx::TrainedModel trained = mx::trainModel(set, components, options);
      trained.model.model_version = model_version;
      trained.model.metadata.source = source;
      trained.model.training["data_file"] = demos_path;
      trained.model.training["data_sha256"] = mx::fileSha256(demos_path);
      if (!selection_json.is_null()) trained.model.training["selection"] = selection_json;
      mx::writeModelFile(output_path, trained.model);
      std::printf("wrote %s: K = %d, mean log-likelihood %.4f, %d iterations%s, training RMSE of rho %.6g\n",
                  output_path.c_str(), components, trained.fit.mean_log_likelihood, trained.fit.iterations,
                  trained.fit.converged ? "" : " (not converged)", mx::predictionRmse(trained.model, set));
      return 0;
    }

    if (train_plus->parsed()) {
      std::vector<mx::PlusSamples> parts;
      std::string hashes;
      for (const std::string& path : plus_paths) {
        parts.push_back(mx::readPlusSamples(path));
        hashes += (hashes.empty() ? "" : " ") + mx::fileSha256(path);
      }
      const mx::PlusSamples samples = mx::mergePlusSamples(parts);
      std::fprintf(stderr, "ILVS+: %zu samples in %zu demonstrations\n", samples.samples.size(), samples.demoIds().size());
      mx::PlusTrainOptions options = plus_defaults;
      options.base = em.options(false);
      int components = 0;
      nlohmann::json selection_json;
      std::optional<mx::IlvsPlusModel> chosen;
      if (components_text == "auto") {
        chosen.emplace();
        const mx::Selection selection =
            mx::selectPlusComponents(samples, 1, plus_k_max, options, quiet ? nullptr : &std::cerr, &*chosen);
        components = selection.chosen;
        selection_json = mx::toJson(selection);
        std::printf("ILVS+: chosen K = %d (lowest %d-fold error of the trust)\n", components, options.folds);
      } else {
        components = std::stoi(components_text);
        if (components < 1 || components > ilvs::kGmrMaxComponents) throw mx::TrainingError("--components out of range");
      }
      mx::ModelFile model = mx::readModelFile(base_path);
      if (!(model.metadata.desired_px - samples.metadata.desired_px).isZero(1e-6) ||
          std::abs(model.metadata.depth_m - samples.metadata.depth_m) > 1e-9) {
        throw mx::TrainingError("the ILVS+ samples were recorded with another geometry than " + base_path + "'s");
      }
      mx::IlvsPlusModel plus = chosen ? std::move(*chosen) : mx::trainIlvsPlus(samples, components, options);
      plus.training["data_files"] = plus_paths;
      plus.training["data_sha256"] = hashes;
      if (!selection_json.is_null()) plus.training["selection"] = selection_json;
      model.plus = plus;
      mx::writeModelFile(output_path, model);
      std::printf("wrote %s: ILVS+ K = %d, training RMSE of the trust %.6g, fade %.2f .. %.2f (log-density)\n", output_path.c_str(),
                  components, mx::plusPredictionRmse(plus, samples), plus.tables.fade_zero_log_density,
                  plus.tables.fade_full_log_density);
      return 0;
    }

    if (training_set->parsed()) {
      const mx::Demonstrations demos = mx::readDemonstrations(demos_path);
      const mx::TrainingSet set = mx::buildTrainingSet(demos);
      mx::ModelFile scaling_only;  // the scaling and metadata parts of a model file
      scaling_only.scaling = mx::fitScaling(set.joint, set_scale_floor);
      scaling_only.metadata = mx::metadataOf(set.geometry);
      scaling_only.metadata.source = demos.metadata.source;
      const mx::SampleMatrix standardized = mx::standardize(set.joint, scaling_only.scaling);
      std::ostringstream csv;
      csv.precision(17);
      csv << "eps_vx,eps_vy,eps_vz,eps_wx,eps_wy,eps_wz,rho_vx,rho_vy,rho_vz,rho_wx,rho_wy,rho_wz\n";
      for (Eigen::Index r = 0; r < standardized.rows(); ++r) {
        for (Eigen::Index c = 0; c < standardized.cols(); ++c) csv << (c ? "," : "") << standardized(r, c);
        csv << "\n";
      }
      writeText(output_path, csv.str());
      const nlohmann::json full = mx::toJson(scaling_only);
      nlohmann::json sidecar = {{"scaling", full["scaling"]},
                                {"metadata", full["metadata"]},
                                {"training", {{"data_file", demos_path}, {"data_sha256", mx::fileSha256(demos_path)},
                                              {"scale_floor_fraction", set_scale_floor}}}};
      if (scaling_path.empty()) scaling_path = output_path + ".scaling.json";
      writeText(scaling_path, sidecar.dump(1) + "\n");
      std::printf("wrote %s (%ld standardized samples) and %s\n", output_path.c_str(), long(standardized.rows()),
                  scaling_path.c_str());
      return 0;
    }

    const mx::ModelFile model = mx::readModelFile(model_path);
    if (compile->parsed()) {
      writeText(output_path, mx::compileHeader(model, compiledHeaderName(name), model_path));
      std::printf("wrote %s (CRC-32 0x%08X)\n", output_path.c_str(), ilvs::codegen::tablesCrc(mx::toModelData(model)));
      return 0;
    }
    if (check->parsed()) {
      // The firmware's own validation, on the float tables the header will hold.
      const ilvs::codegen::FirmwareTables tables = ilvs::codegen::toFirmwareTables(mx::toModelData(model));
      const ilvs::ModelViewT<float> view = tables.view();
      const ilvs::ModelCheck verdict = ilvs::validateModel(view);
      if (verdict != ilvs::ModelCheck::kOk) {
        std::fprintf(stderr, "%s: the firmware would reject these tables: %s\n", model_path.c_str(), ilvs::toString(verdict));
        return 1;
      }
      const std::string plus = model.plus ? ", ILVS+ K = " + std::to_string(model.plus->gmm.components()) : "";
      std::printf("%s: ok (K = %d%s, CRC-32 0x%08X)\n", model_path.c_str(), model.gmm.components(), plus.c_str(), view.crc32);
      if (!check_demos_path.empty()) {
        const mx::TrainingSet set = mx::buildTrainingSet(mx::readDemonstrations(check_demos_path));
        std::printf("%s: mean log-likelihood %.10g (standardized with the model's scaling), RMSE of rho %.6g\n",
                    check_demos_path.c_str(), mx::meanLogLikelihood(model.gmm, mx::standardize(set.joint, model.scaling)),
                    mx::predictionRmse(model, set));
      }
      if (!header_path.empty()) {
        if (mx::readTextFile(header_path) != mx::compileHeader(model, compiledHeaderName(name), model_path)) {
          std::fprintf(stderr, "%s: differs from what 'ilvs-export compile %s --name %s' writes\n", header_path.c_str(),
                       model_path.c_str(), name.c_str());
          return 1;
        }
        std::printf("%s: matches the model\n", header_path.c_str());
      }
      return 0;
    }
    if (info->parsed()) {
      const mx::DemoMetadata& m = model.metadata;
      std::printf("model file     %s (model version %u)\n", model_path.c_str(), model.model_version);
      std::printf("components     K = %d, full covariances over (eps, rho), 12-D\n", model.gmm.components());
      std::printf("lambda         %g 1/s\nZ*             %g m\n", m.lambda, m.depth_m);
      std::printf("camera         fx %g fy %g cx %g cy %g px, %u x %u\n", m.camera.fx_px, m.camera.fy_px, m.camera.cx_px,
                  m.camera.cy_px, m.camera.width_px, m.camera.height_px);
      std::printf("tables CRC-32  0x%08X\n", ilvs::codegen::tablesCrc(mx::toModelData(model)));
      if (model.plus) {
        std::printf("ILVS+          K = %d over ((eps, Delta), tau), 13-D; fade %g .. %g\n", model.plus->gmm.components(),
                    model.plus->tables.fade_zero_log_density, model.plus->tables.fade_full_log_density);
      }
      if (!model.training.empty()) std::printf("training       %s\n", model.training.dump().c_str());
      return 0;
    }
  } catch (const mx::FormatError& e) {
    std::fprintf(stderr, "ilvs-export: %s\n", e.what());
    return 1;
  } catch (const mx::TrainingError& e) {
    std::fprintf(stderr, "ilvs-export: %s\n", e.what());
    return 1;
  }
  return 0;
}
