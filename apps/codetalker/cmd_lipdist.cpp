#include <filesystem>
#include <iostream>

#include "codetalker/eval/codebook.h"
#include "codetalker/eval/lips.h"
#include "codetalker/eval/plot.h"
#include "codetalker/eval/region.h"
#include "codetalker/io/error.h"
#include "codetalker/io/mesh.h"
#include "command.h"

namespace codetalker::cli {

Command lipdist_command() {
  return {"lipdist", "Per-frame upper-to-lower lip distance of sequences: line plot (PNG + SVG) and CSV",
          [](CLI::App& sub, const GlobalOptions& g) {
            struct Args {
              std::vector<std::string> seqs;
              int64_t upper = -1, lower = -1, stride = 1;
              double fps = 30;
              std::string out, mesh, region, title = "Lip distance";
              bool one_based = false, allow_length = false;
            };
            auto a = std::make_shared<Args>();
            sub.add_option("--seq", a->seqs, "PATH.npy[:LABEL] of shape (T, V*3) or (T, V, 3); repeat (first = GT)")
                ->required();
            sub.add_option("--upper-lip", a->upper,
                           "Upper-lip vertex (default: FLAME 3531, BIWI 10441; see --mesh)");
            sub.add_option("--lower-lip", a->lower, "Lower-lip vertex (default: FLAME 3504, BIWI 12933)");
            sub.add_option("--mesh", a->mesh,
                           "Find the lip pair on this template instead: the closest two midline vertices of "
                           "--lip-region at least 8 edges apart (how the defaults were chosen)");
            sub.add_option("--lip-region", a->region, "Region for --mesh (.txt, .npy or FLAME_masks.pkl:KEY)");
            sub.add_flag("--one-based", a->one_based, "--lip-region indices are 1-based");
            sub.add_option("--fps", a->fps, "Frame rate of the sequences (30 VOCASET, 25 BIWI)")->check(CLI::PositiveNumber);
            sub.add_option("--stride", a->stride,
                           "Keep every N-th frame of the ground truth (the first --seq; 2 for raw 60 fps VOCASET "
                           "files): predictions are at the dataset's frame rate already")
                ->check(CLI::PositiveNumber);
            sub.add_flag("--allow-length-mismatch", a->allow_length,
                         "Plot sequences more than one frame longer or shorter than the ground truth (after "
                         "--stride) instead of failing");
            sub.add_option("--title", a->title, "Plot title");
            sub.add_option("--out", a->out, "Output figure FIG.png or FIG.svg: writes FIG.png, FIG.svg and FIG.csv")
                ->required();
            return [a, &g]() {
              namespace fs = std::filesystem;
              std::string ext = fs::path(a->out).extension().string();
              for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
              if (ext != ".png" && ext != ".svg") throw Error("lipdist: --out must end in .png or .svg");
              const std::string base = (fs::path(a->out).parent_path() / fs::path(a->out).stem()).string();
              std::vector<eval::Motion> motions;
              std::vector<std::string> labels;
              for (const std::string& spec : a->seqs) {
                std::string path = spec, label;
                size_t colon = spec.rfind(':');
                if (colon != std::string::npos && spec.find(".npy") != std::string::npos &&
                    colon > spec.rfind(".npy")) {
                  path = spec.substr(0, colon);
                  label = spec.substr(colon + 1);
                }
                if (label.empty()) label = fs::path(path).stem().string();
                const bool gt = motions.empty();
                motions.push_back(eval::load_motion(path, gt ? 0 : motions[0].vertices, gt ? a->stride : 1));
                // The rule of eval (eval/metrics.h): a sequence at another frame rate than the
                // ground truth is an error, not a curve squeezed onto its time axis.
                if (!gt) eval::compared_frames(motions[0].frames, motions.back().frames, a->allow_length, path);
                labels.push_back(label);
              }
              const int64_t V = motions[0].vertices;
              eval::LipPair p{a->upper, a->lower};
              if (!a->mesh.empty()) {
                if (a->region.empty()) throw Error("lipdist: --mesh needs --lip-region");
                io::Mesh m = io::read_mesh(a->mesh);
                if (m.num_vertices() != V)
                  throw FormatError(a->mesh, "has " + std::to_string(m.num_vertices()) + " vertices, sequences " +
                                                 std::to_string(V));
                eval::LipPair f = eval::find_lip_pair(m, eval::read_region(a->region, a->one_based, V));
                if (p.upper < 0) p.upper = f.upper;
                if (p.lower < 0) p.lower = f.lower;
              }
              eval::LipPair d = eval::default_lip_pair(V);
              if (p.upper < 0) p.upper = d.upper;
              if (p.lower < 0) p.lower = d.lower;
              if (p.upper < 0 || p.lower < 0)
                throw Error("lipdist: no default lip vertices for a " + std::to_string(V) +
                            "-vertex topology; pass --upper-lip/--lower-lip or --mesh with --lip-region");
              eval::LinePlot plot;
              plot.title = a->title + " (vertices " + std::to_string(p.upper) + " / " + std::to_string(p.lower) + ")";
              plot.xlabel = "time (s)";
              plot.ylabel = "upper-lower lip distance";
              size_t longest = 0;
              std::vector<std::vector<double>> dist;
              for (size_t i = 0; i < motions.size(); ++i) {
                dist.push_back(eval::lip_distance(motions[i], p));
                eval::Series s;
                s.label = labels[i];
                for (size_t t = 0; t < dist.back().size(); ++t) {
                  s.x.push_back(static_cast<double>(t) / a->fps);
                  s.y.push_back(dist.back()[t]);
                }
                longest = std::max(longest, dist.back().size());
                plot.series.push_back(std::move(s));
              }
              std::vector<std::string> header = {"frame", "time_s"};
              header.insert(header.end(), labels.begin(), labels.end());
              std::vector<std::vector<std::string>> rows;
              char buf[64];
              for (size_t t = 0; t < longest; ++t) {
                std::vector<std::string> r = {std::to_string(t)};
                std::snprintf(buf, sizeof buf, "%.6f", static_cast<double>(t) / a->fps);
                r.push_back(buf);
                for (const auto& dd : dist) {
                  if (t < dd.size()) {
                    std::snprintf(buf, sizeof buf, "%.9g", dd[t]);
                    r.push_back(buf);
                  } else {
                    r.push_back("");
                  }
                }
                rows.push_back(std::move(r));
              }
              eval::write_line_plot(base + ".png", plot);
              eval::write_line_plot(base + ".svg", plot);
              eval::write_csv(base + ".csv", header, rows);
              if (!g.quiet) {
                std::cout << "lip vertices: upper " << p.upper << ", lower " << p.lower << "\n";
                for (size_t i = 0; i < dist.size(); ++i) {
                  double mn = 1e300, mx = -1e300, mean = 0;
                  for (double x : dist[i]) {
                    mn = std::min(mn, x);
                    mx = std::max(mx, x);
                    mean += x;
                  }
                  std::printf("  %-24s %6zu frames  min %.6g  mean %.6g  max %.6g\n", labels[i].c_str(),
                              dist[i].size(), mn, mean / dist[i].size(), mx);
                }
                std::cout << "wrote " << base << ".png, " << base << ".svg, " << base << ".csv\n";
              }
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
