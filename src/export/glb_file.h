// Writing a .glb with its speech beside it, for the glTF writers (src/export/gltf*.cpp).
#pragma once

#include <functional>
#include <string>

namespace codetalker::exporter::detail {

// Writes bytes(audio_uri) to out_path atomically. With an audio_path, the audio is copied beside
// it (audio_path_beside, also atomic) and bytes() gets its file name to reference; the audio
// is read, and bytes() built, before anything is written.
void write_glb_with_audio(const std::string& out_path, const std::string& audio_path,
                          const std::function<std::string(const std::string& audio_uri)>& bytes);

}  // namespace codetalker::exporter::detail
