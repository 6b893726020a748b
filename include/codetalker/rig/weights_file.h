// Solved blendshape weights as files (docs/RIG.md):
//   .json  {"fps", "names": [rig names], "weights": [[K values] per frame],
//           "arkit": {rig name: ARKit name}, "unmapped": [...], "inactive": [...], "report": {...}}
//   .csv   Live Link Face's layout (Unreal's LiveLinkFaceImporter): Timecode,BlendShapeCount,
//          the 52 ARKit columns in ARKit order (EyeBlinkLeft, ...), then the head and eye
//          rotations (zero). ARKit names the rig lacks are 0.
// Both round weights to 6 decimals, so the CSV's values equal the JSON's.
#pragma once

#include <string>

#include "codetalker/rig.h"
#include "codetalker/rig/arkit.h"

namespace codetalker::rig {

std::string weights_json(const Solution& solution, double fps);
std::string live_link_csv(const Solution& solution, double fps);
// Live Link Face's timecode of frame `frame` at `fps`: "HH:MM:SS:FF.mmm" (FF the frame within
// its second, mmm the thousandths of a frame).
std::string live_link_timecode(int64_t frame, double fps);

enum class WeightsFormat { Json, Csv, Glb };
// The format `path`'s extension names (.json, .csv or .glb, any case); throws FormatError naming
// the file for any other (.gltf: "use .glb").
WeightsFormat weights_format(const std::string& path);

// Writes `path` in weights_format(path), atomically. A .glb (the rig scene animated) is
// written by exporter::write_rig_glb (include/codetalker/export/character.h), not here: Error.
void write_weights(const std::string& path, const Solution& solution, double fps);

}  // namespace codetalker::rig
