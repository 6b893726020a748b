#include "codetalker/rig/arkit.h"

#include <cctype>

namespace codetalker::rig {

namespace {

bool is_separator(char c) { return c == '_' || c == '-' || c == '.' || c == ' ' || c == ':' || c == '|'; }

// Lower case, letters and digits only.
std::string squash(const std::string& s) {
  std::string out;
  for (char c : s)
    if (std::isalnum(static_cast<unsigned char>(c))) out += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

// A one-letter side suffix: "_L", ".r", " L" after a separator, or a capital L/R right after a
// lower-case letter (eyeBlinkL). Returns the name without it and "left"/"right" in `side`.
std::string strip_side_letter(const std::string& name, std::string* side) {
  const size_t n = name.size();
  if (n < 2) return name;
  const char last = name[n - 1], before = name[n - 2];
  const char l = static_cast<char>(std::tolower(static_cast<unsigned char>(last)));
  if (l != 'l' && l != 'r') return name;
  const bool after_separator = is_separator(before);
  const bool camel = std::isupper(static_cast<unsigned char>(last)) && std::islower(static_cast<unsigned char>(before));
  if (!after_separator && !camel) return name;
  *side = l == 'l' ? "left" : "right";
  return name.substr(0, after_separator ? n - 2 : n - 1);
}

}  // namespace

const std::vector<std::string>& arkit_names() {
  static const std::vector<std::string> names = {
      "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft", "eyeSquintLeft",
      "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
      "eyeSquintRight", "eyeWideRight", "jawForward", "jawRight", "jawLeft", "jawOpen", "mouthClose", "mouthFunnel",
      "mouthPucker", "mouthRight", "mouthLeft", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft",
      "mouthFrownRight", "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
      "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft", "mouthPressRight",
      "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight", "browDownLeft",
      "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "cheekPuff", "cheekSquintLeft",
      "cheekSquintRight", "noseSneerLeft", "noseSneerRight", "tongueOut"};
  return names;
}

int arkit_index(const std::string& rig_name) {
  static const std::vector<std::string> keys = [] {
    std::vector<std::string> k;
    for (const std::string& n : arkit_names()) k.push_back(squash(n));
    return k;
  }();
  std::string side;
  const std::string body = strip_side_letter(rig_name, &side);
  const std::string key = squash(body) + side;
  // The longest ARKit name the key ends with, starting at a word boundary of the original
  // (so "blendShape1.jawOpen" and "head_jawOpen" map, "xjawOpen" does not by accident of
  // spelling: the prefix must end in a separator, a digit or a case change).
  int best = -1;
  size_t best_len = 0;
  for (size_t i = 0; i < keys.size(); ++i) {
    const std::string& k = keys[i];
    if (k.size() > key.size() || key.compare(key.size() - k.size(), k.size(), k) != 0) continue;
    if (k.size() < key.size()) {
      // Where the match starts in `body`: count letters/digits from its end.
      size_t letters = k.size() - side.size(), pos = body.size();
      while (pos > 0 && letters > 0) {
        --pos;
        if (std::isalnum(static_cast<unsigned char>(body[pos]))) --letters;
      }
      const char prev = pos > 0 ? body[pos - 1] : ' ';
      const bool boundary = is_separator(prev) || std::isdigit(static_cast<unsigned char>(prev)) ||
                            (std::islower(static_cast<unsigned char>(prev)) && std::isupper(static_cast<unsigned char>(body[pos])));
      if (!boundary) continue;
    }
    if (k.size() > best_len) {
      best = static_cast<int>(i);
      best_len = k.size();
    }
  }
  return best;
}

ArkitMapping map_to_arkit(const std::vector<std::string>& rig_names) {
  ArkitMapping m;
  std::vector<char> taken(arkit_names().size(), 0);
  for (const std::string& name : rig_names) {
    int a = arkit_index(name);
    if (a < 0) m.unmapped.push_back(name);
    else if (taken[static_cast<size_t>(a)]) {
      m.duplicates.push_back(name);
      a = -1;
    } else taken[static_cast<size_t>(a)] = 1;
    m.arkit.push_back(a);
  }
  for (size_t i = 0; i < taken.size(); ++i)
    if (!taken[i]) m.missing.push_back(arkit_names()[i]);
  return m;
}

}  // namespace codetalker::rig
