// Dataset preparation from the raw VOCASET and BIWI releases (the released preprocessing):
// turns the distributed files into the training layout
//   <out>/vertices_npy/<subject>_<sentence>.npy   (T, V*3)
//   <out>/wav/<subject>_<sentence>.wav
//   <out>/templates.pkl                          subject -> (V, 3)
// without MATLAB or Python. Every output file is written atomically
// (temporary + rename), so an interrupted run leaves no half-written file and a
// later run skips the sequences already finished. Problems with one sequence
// (missing files, frame gaps, inconsistent vertex counts, corrupt archives) are
// collected per file in the report instead of aborting the whole run.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/io/array.h"

namespace codetalker::data {

struct PrepareIssue {
  enum class Severity { Warning, Error };
  Severity severity = Severity::Error;
  std::string sequence;  // "<subject>_<sentence>", or "" for dataset-level problems
  std::string path;      // the offending file
  std::string what;
};

struct PrepareOptions {
  bool quiet = false;        // no progress line on a TTY
  bool force = false;        // rewrite sequences that are already finished
  bool allow_gaps = false;   // write sequences with missing frame numbers (warning instead of error)
  // VOCASET: rewrite templates.pkl as a protocol-2 pickle of (V,3) arrays
  // instead of copying the released file byte for byte.
  bool normalise_templates = false;
  // BIWI: dtype of vertices_npy (F32 or F64); templates.pkl is always float64.
  io::DType biwi_vertex_dtype = io::DType::F32;
  // BIWI: sample rate of the extracted wav files (the released preprocessing: 44.1 kHz).
  int biwi_sample_rate = 44100;
};

struct PrepareReport {
  std::string dataset;                // "vocaset" or "biwi"
  std::vector<std::string> subjects;  // subjects with at least one sequence written or finished
  int64_t sequences = 0;              // sequences with vertices (written now or earlier)
  int64_t written = 0;                // vertex files written by this run
  int64_t skipped_finished = 0;       // sequences already finished (resume)
  int64_t wavs = 0;                   // wav files present after the run
  int64_t frames = 0;                 // motion frames over all sequences (as stored, before [::2])
  double audio_seconds = 0.0;         // total audio duration over the wav files
  std::vector<std::string> missing_audio;   // sequences with vertices but no audio
  std::vector<std::string> missing_frames;  // sequences with audio but no vertices
  std::vector<PrepareIssue> issues;

  int64_t errors() const;
  // Human-readable summary, one fact per line, then the issues one per line.
  std::string summary() const;
};

// VOCASET: reads <raw>/data_verts.npy (memory-mapped; pages are released after
// each sequence so memory stays bounded), raw_audio_fixed.pkl,
// subj_seq_to_idx.pkl and templates.pkl, as FaceFormer/CodeTalker's
// process_voca_data.py does: rows in frame order reshaped to (T, V*3) in the
// stored dtype (byte-identical to np.save), wav files byte-identical to
// scipy.io.wavfile.write of the stored samples at the stored rate.
// Throws FormatError for dataset-level problems (a missing or malformed input file).
PrepareReport prepare_vocaset(const std::string& raw_dir, const std::string& out_dir,
                              const PrepareOptions& opts = {});

// BIWI: frames from <raw>/faces/<subject>/<sentence>/*.vl, or from the
// per-sentence archives faces/<subject>/<sentence>.tar|.tgz|.tar.gz (read
// in-process with libarchive); templates from rigid_scans/<subject>.obj; audio
// from videos/<subject>_<sentence>.flv (decoded in-process with FFmpeg's
// libraries, mixed to mono, resampled to opts.biwi_sample_rate, 16-bit PCM).
// Every frame and template goes through normalise_biwi_mesh. Also writes
// <out>/BIWI.ply (first subject's normalised template with the shared faces).
PrepareReport prepare_biwi(const std::string& raw_dir, const std::string& out_dir,
                           const PrepareOptions& opts = {});

// ---- building blocks (exposed for tests and tools) ----

// A BIWI .vl frame: an unsigned vertex count (4- or 8-byte little-endian: the
// width is the one for which the file size is exactly header + 12*count) and
// count*3 float32 coordinates. Anything else is a FormatError naming `name`.
struct VlFrame {
  int header_bytes = 0;     // 4 or 8
  int64_t num_vertices = 0;
  std::vector<float> xyz;   // num_vertices*3
};
VlFrame parse_vl(const uint8_t* data, size_t size, const std::string& name);
VlFrame read_vl(const std::string& path);
// The bytes of a .vl file (for fixtures): header_bytes 4 or 8.
std::vector<uint8_t> vl_bytes(const std::vector<float>& xyz, int header_bytes = 4);

// Total surface area of a triangle mesh (xyz: V*3, faces: F*3), in double.
double surface_area(const std::vector<double>& xyz, const std::vector<int32_t>& faces);
// As the released preprocessing: rotate by pi about x (y, z negated), centre on the vertex mean,
// divide by sqrt(total surface area). In place. Throws Error for a zero area.
void normalise_biwi_mesh(std::vector<double>& xyz, const std::vector<int32_t>& faces);

// The frame number of a .vl file name: the last run of digits in its stem
// ("frame_0012.vl" -> 12); -1 when there is none.
int64_t vl_frame_number(const std::string& filename);

// The exact bytes scipy.io.wavfile.write(path, rate, samples) writes for a
// numpy array of dtype u8/i16/i32/i64/f32/f64, 1-D (mono) or (n, channels).
std::vector<uint8_t> scipy_wav_bytes(const io::Array& samples, int sample_rate);

// Audio decoded with FFmpeg's libraries (io::read_media_audio): the best audio
// stream, channels averaged to mono, resampled to `sample_rate` (0 = keep the
// stream's rate), as 16-bit PCM. `demuxer` restricts the container ("flv" for
// BIWI's videos; "" = any of io::kMediaDemuxers).
struct DecodedAudio {
  std::vector<int16_t> samples;
  int sample_rate = 0;
  int source_rate = 0;
  int source_channels = 0;
  std::string codec;
};
DecodedAudio decode_audio(const std::string& path, int sample_rate = 0, const std::string& demuxer = "");

// Writes an FLV holding one audio stream (for fixtures and tests), encoded with
// FFmpeg: codec "pcm_s16le" (lossless) or any audio encoder FFmpeg has that FLV
// accepts (e.g. "adpcm_swf", "aac", "libmp3lame"). `interleaved` has
// frames*channels samples. Atomic.
void write_audio_flv(const std::string& path, const std::vector<int16_t>& interleaved,
                     int channels, int sample_rate, const std::string& codec = "pcm_s16le");

// Builds a synthetic raw dataset of the given size in `work_dir`, prepares it
// and returns a small table (frames/s, MB/s) for the CLI's --bench.
std::string bench_prepare(const std::string& dataset, const std::string& work_dir);

}  // namespace codetalker::data
