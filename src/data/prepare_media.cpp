// Audio of BIWI's videos (FLV) as 16-bit PCM, and FLV fixtures: thin layers over io/media.h.
#include "codetalker/data/prepare.h"

#include <algorithm>
#include <cmath>

#include "codetalker/io/media.h"

namespace codetalker::data {

DecodedAudio decode_audio(const std::string& path, int sample_rate, const std::string& demuxer) {
  io::MediaReadOptions opts;
  opts.sample_rate = sample_rate;
  opts.demuxer = demuxer;
  opts.max_seconds = 4 * 3600.0;
  const io::MediaAudio a = io::read_media_audio(path, opts);
  DecodedAudio out;
  out.sample_rate = a.sample_rate;
  out.source_rate = a.source_rate;
  out.source_channels = a.source_channels;
  out.codec = a.codec;
  out.samples.resize(a.samples.size());
  for (size_t i = 0; i < a.samples.size(); ++i) {
    const double x = std::nearbyint(double(a.samples[i]) * 32768.0);
    out.samples[i] = int16_t(std::clamp(x, -32768.0, 32767.0));
  }
  return out;
}

void write_audio_flv(const std::string& path, const std::vector<int16_t>& interleaved, int channels,
                     int sample_rate, const std::string& codec_name) {
  io::write_media_audio(path, interleaved, channels, sample_rate, codec_name, "flv");
}

}  // namespace codetalker::data
