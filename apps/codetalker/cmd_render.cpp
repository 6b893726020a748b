// codetalker render: headless video (H.264 + AAC) or PNG frames of animations.
#include <array>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "codetalker/data/traits.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/render/animation.h"
#include "command.h"

namespace codetalker::cli {

namespace {

struct RenderArgs {
  std::string vertices, wav, out, frames_dir, dataset, background = "black", labels, aa, rotation;
  std::vector<std::string> meshes, side_by_side;
  int fps = 0, size = 800, msaa = 4, crf = 18, bench_frames = 60;
  std::string preset = "veryfast";
  bool bench = false;
};

// "X,Y,Z" in degrees → a Rodrigues vector in radians.
std::array<double, 3> parse_rotation(const std::string& text) {
  std::array<double, 3> r{};
  std::stringstream in(text);
  std::string item;
  int n = 0;
  while (std::getline(in, item, ',')) {
    if (n == 3) throw Error("--rotation takes three angles X,Y,Z in degrees, got '" + text + "'");
    try {
      size_t used = 0;
      r[size_t(n)] = std::stod(item, &used) * 3.14159265358979323846 / 180.0;
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw Error("--rotation: '" + item + "' is not a number (X,Y,Z in degrees)");
    }
    ++n;
  }
  if (n != 3) throw Error("--rotation takes three angles X,Y,Z in degrees, got '" + text + "'");
  return r;
}

std::vector<std::string> split_labels(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  std::string item;
  while (std::getline(in, item, ',')) out.push_back(item);
  return out;
}

int run_bench(const RenderArgs& a) {
  if (a.meshes.empty()) throw Error("render --bench needs --mesh (FLAME_sample.ply and/or BIWI.ply)");
  std::vector<render::BenchRow> rows;
  for (const std::string& path : a.meshes) {
    io::Mesh mesh = io::read_mesh(path);
    const render::Dataset d = render::dataset_for_mesh(a.dataset, mesh.num_vertices(), path);
    const std::string name = d == render::Dataset::Vocaset ? "FLAME" : "BIWI";
    std::vector<render::AntiAliasing> modes = {render::AntiAliasing::Fxaa, render::AntiAliasing::Msaa,
                                               render::AntiAliasing::None};
    if (!a.aa.empty()) modes = {render::parse_antialiasing(a.aa)};
    for (render::AntiAliasing aa : modes)
      rows.push_back(render::bench_render(name, mesh.faces, mesh.vertices, d, a.size, a.bench_frames,
                                          a.preset, aa, a.msaa));
  }
  std::cout << render::format_bench_table(rows);
  return 0;
}

int run_render(const RenderArgs& a, bool quiet) {
  if (a.meshes.size() != 1) throw Error("render needs exactly one --mesh");
  if (a.vertices.empty()) throw Error("render needs --vertices anim.npy");
  if (a.out.empty() && a.frames_dir.empty()) throw Error("render needs --out video.mp4 and/or --frames-dir DIR");
  if (a.background != "black" && a.background != "white")
    throw Error("--background must be black or white, not '" + a.background + "'");
  // The video and the frames appear together, or neither (a failure on the way).
  io::OutputSet outputs;
  const std::string video = a.out.empty() ? "" : outputs.stage(a.out);
  const std::string frames_dir = a.frames_dir.empty() ? "" : outputs.stage(a.frames_dir);
  const std::string& mesh_path = a.meshes[0];
  io::Mesh mesh = io::read_mesh(mesh_path);
  // A mesh of neither dataset gets VOCASET's intrinsics and fps, and a camera framing its box.
  const bool known = !a.dataset.empty() || data::dataset_traits_for_vertices(mesh.num_vertices()) != nullptr;
  const render::Dataset d =
      known ? render::dataset_for_mesh(a.dataset, mesh.num_vertices(), mesh_path) : render::Dataset::Vocaset;

  std::vector<std::string> paths = {a.vertices};
  paths.insert(paths.end(), a.side_by_side.begin(), a.side_by_side.end());
  std::vector<std::string> labels;
  if (!a.labels.empty()) {
    labels = split_labels(a.labels);
    if (labels.size() != paths.size())
      throw Error("--labels has " + std::to_string(labels.size()) + " names for " +
                  std::to_string(paths.size()) + " animations");
  } else if (paths.size() > 1) {
    for (const auto& p : paths) labels.push_back(std::filesystem::path(p).stem().string());
  }
  std::vector<render::Animation> anims;
  for (const auto& p : paths) anims.push_back(render::load_animation(p, mesh.num_vertices()));

  render::RenderJob job;
  job.faces = mesh.faces;
  job.num_vertices = mesh.num_vertices();
  for (size_t i = 0; i < anims.size(); ++i)
    job.clips.push_back({anims[i].frames.data(), anims[i].num_frames, labels.empty() ? "" : labels[i]});
  job.labels = !labels.empty();
  // The released camera when the mesh sits in its view as the datasets' do, else its box framed.
  job.settings = render::camera_for_mesh(render::settings_for(d, a.size, a.background == "white"),
                                         anims[0].frames.data(), mesh.num_vertices());
  job.settings.aa = a.aa.empty() ? render::AntiAliasing::Fxaa : render::parse_antialiasing(a.aa);
  job.settings.msaa = a.msaa;
  if (!a.rotation.empty()) job.settings.rotation = parse_rotation(a.rotation);
  job.fps = a.fps > 0 ? a.fps : render::dataset_fps(d);
  job.set_audio(a.wav);
  job.video_path = video;
  job.frames_dir = frames_dir;
  job.preset = a.preset;
  job.crf = a.crf;
  job.quiet = quiet;
  render::RenderSummary s = render::render_animation(job);
  outputs.commit();
  if (!quiet) {
    std::cerr << "render: " << s.frames << " frames " << s.width << "x" << s.height << " at "
              << job.fps << " fps in " << s.seconds << " s (" << s.frames / s.seconds
              << " frames/s)";
    if (!a.out.empty()) std::cerr << " -> " << a.out;
    if (!a.frames_dir.empty()) std::cerr << (a.out.empty() ? " -> " : " + ") << a.frames_dir;
    std::cerr << "\n";
  }
  return 0;
}

}  // namespace

Command render_command() {
  return {"render", "Render animations to an H.264/AAC video or PNG frames (headless OpenGL)",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto a = std::make_shared<RenderArgs>();
            sub.add_option("--vertices", a->vertices, "Animation .npy, (T, V*3) or (T, V, 3)");
            sub.add_option("--mesh", a->meshes, "Template mesh whose faces are drawn (.ply/.obj, any size and position)")
                ->check(CLI::ExistingFile);
            sub.add_option("--wav", a->wav, "Speech to mux as AAC (padded/cut to the animation)")
                ->check(CLI::ExistingFile);
            sub.add_option("--out", a->out, "Output video (.mp4)");
            sub.add_option("--dataset", a->dataset,
                           "vocaset or BIWI: camera and fps (default: from the vertex count; any other mesh is framed by its bounding box at 30 fps)");
            sub.add_option("--fps", a->fps, "Frame rate (default: 30 vocaset, 25 BIWI)")
                ->check(CLI::Range(1, 240));
            sub.add_option("--background", a->background, "black or white");
            sub.add_option("--size", a->size, "Image size of one face (square, even)");
            sub.add_option("--frames-dir", a->frames_dir, "Also (or only) write frame_NNNNNN.png here");
            sub.add_option("--side-by-side", a->side_by_side,
                           "More animations shown to the right (same mesh)");
            sub.add_option("--labels", a->labels, "Comma-separated labels, one per animation");
            sub.add_option("--aa", a->aa,
                           "Anti-aliasing: fxaa (default; a post-pass, fast), msaa (multisampling, sharpest, "
                           "~2x the CPU time) or none; --bench without --aa times all three")
                ->check(CLI::IsMember({"fxaa", "msaa", "none"}));
            sub.add_option("--msaa", a->msaa, "Samples for --aa msaa")->check(CLI::Range(2, 16))->capture_default_str();
            sub.add_option("--rotation", a->rotation,
                           "Rotate the face about its first frame's centroid: X,Y,Z in degrees (axis-angle "
                           "vector, e.g. 0,30,0 turns it to one side)");
            sub.add_option("--preset", a->preset, "x264 preset (ultrafast ... veryslow)");
            sub.add_option("--crf", a->crf, "x264 quality (0-51, lower is better)")->check(CLI::Range(0, 51));
            sub.add_flag("--bench", a->bench,
                         "Print render / render+encode frames/s for each --mesh (synthetic motion)");
            sub.add_option("--bench-frames", a->bench_frames, "Frames per benchmark row")
                ->check(CLI::Range(1, 100000));
            return [a, &g]() { return a->bench ? run_bench(*a) : run_render(*a, g.quiet); };
          }};
}

}  // namespace codetalker::cli
