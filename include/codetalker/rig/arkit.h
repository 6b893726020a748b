// Apple ARKit's 52 face blendshape names, the common currency of game engines and avatar
// SDKs (Unreal's Live Link Face, Unity, VRM, three.js's Face Cap rig), and the mapping of a
// rig's own target names onto them.
#pragma once

#include <string>
#include <vector>

namespace codetalker::rig {

// The 52 names as ARKit spells them (jawOpen, eyeBlinkLeft, ...), in Live Link Face's CSV
// column order (eyes left, eyes right, jaw, mouth, brows, cheeks, nose, tongue).
const std::vector<std::string>& arkit_names();

// The ARKit index (into arkit_names) a rig target's name stands for, or -1. Accepts case
// variants (JawOpen, jawopen), sides as _L/_R, .L/.R, L/R, Left/Right (eyeBlink_L,
// EyeBlinkLeft), separators (eye_blink_left) and namespace or node prefixes
// (blendShape1.jawOpen, Face:jawOpen, head_jawOpen).
int arkit_index(const std::string& rig_name);

struct ArkitMapping {
  std::vector<int> arkit;               // per rig target: its ARKit index, or -1
  std::vector<std::string> unmapped;    // rig names that are no ARKit name
  std::vector<std::string> duplicates;  // rig names whose ARKit name an earlier target took
  std::vector<std::string> missing;     // ARKit names no rig target maps to
};
// Maps every name; when two targets map to one ARKit name the first keeps it.
ArkitMapping map_to_arkit(const std::vector<std::string>& rig_names);

}  // namespace codetalker::rig
