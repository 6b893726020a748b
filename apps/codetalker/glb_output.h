// Writing an animation as a .glb from a command (export, predict --glb, demo): the library's
// exporter::write_glb plus the summary line (targets, max error, size, time).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/codetalker.h"
#include "codetalker/export/gltf.h"

namespace codetalker::cli {

// The exporter's input for a model's animation of the face `base` (frames not copied: `res`
// must outlive it), at the model's frame rate.
exporter::GlbInput glb_input(const Animation& res, const std::vector<float>& base, const std::vector<int32_t>& faces,
                             const std::string& frames_name, const std::string& mesh_name);

// Creates the output's folder, writes `out` (and the audio `wav` beside it when not empty).
// `frames`: num_frames × base.size().
exporter::GlbStats write_glb_file(exporter::GlbInput in, const std::string& out, const std::string& wav);
// The speech to put beside a .glb: it must decode (FormatError naming it otherwise); unless
// quiet, a note on stderr when its length and the animation's differ by more than 2 frames.
void check_speech(const std::string& wav, int64_t num_frames, double fps, bool quiet);

// exporter::describe on stderr, and where the audio went: once the file is in place at `out`.
void print_glb_written(const exporter::GlbStats& s, const std::string& out, const std::string& wav);

}  // namespace codetalker::cli
