#include "codetalker/io/media.h"

extern "C" {
#include <libavutil/channel_layout.h>
}

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <memory>

#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/reading.h"
#include "libav.h"

namespace codetalker::io {

// libavformat demuxer names (a token of AVInputFormat::name).
const char* const kMediaDemuxers =
    "wav,w64,flac,ogg,mp3,aac,aiff,caf,mov,mp4,m4a,3gp,matroska,webm,flv,avi,asf,au,amr";

namespace {

using namespace libav;

// Opens `path` as a local file only: an explicit "file:" URL (so "http://…" or "concat:…"
// is a file name, not a protocol), the file protocol alone, and the allowed demuxers.
InputPtr open_input(const std::string& path, const std::string& demuxer) {
  if (::access(path.c_str(), F_OK) != 0) throw FormatError(path, "audio file does not exist");
  const AVInputFormat* forced = nullptr;
  if (!demuxer.empty()) {
    forced = av_find_input_format(demuxer.c_str());
    if (!forced) throw FormatError(path, "FFmpeg has no demuxer '" + demuxer + "'");
  }
  AVDictionary* raw_opts = nullptr;
  av_dict_set(&raw_opts, "protocol_whitelist", "file", 0);
  av_dict_set(&raw_opts, "format_whitelist", demuxer.empty() ? kMediaDemuxers : demuxer.c_str(), 0);
  DictPtr opts(raw_opts);
  AVFormatContext* raw = avformat_alloc_context();
  if (!raw) throw_out_of_memory(path);
  raw->probesize = 5 << 20;  // bounded probing
  AVDictionary* o = opts.release();
  const int err = avformat_open_input(&raw, ("file:" + path).c_str(), forced, &o);  // frees raw on failure
  av_dict_free(&o);
  if (err < 0) {
    throw FormatError(path, demuxer.empty() ? "not a media file FFmpeg may read here (" + error_text(err) + ")"
                                            : "cannot open as " + demuxer + ": " + error_text(err));
  }
  return InputPtr(raw);
}

}  // namespace

static MediaAudio decode_media_audio(const std::string& path, const MediaReadOptions& opts);

MediaAudio read_media_audio(const std::string& path, const MediaReadOptions& opts) {
  return guard_reading(path, [&] { return decode_media_audio(path, opts); });
}

static MediaAudio decode_media_audio(const std::string& path, const MediaReadOptions& opts) {
  av_log_set_level(AV_LOG_FATAL);  // FFmpeg's own lines would repeat what the FormatError says
  if (::access(path.c_str(), F_OK) == 0) check_wav_complete(path);
  auto fmt = open_input(path, opts.demuxer);
  int err = avformat_find_stream_info(fmt.get(), nullptr);
  if (err < 0) throw FormatError(path, "cannot read stream info: " + error_text(err));
  const AVCodec* codec = nullptr;
  const int si = av_find_best_stream(fmt.get(), AVMEDIA_TYPE_AUDIO, -1, -1, &codec, 0);
  if (si < 0 || !codec)
    throw FormatError(path, si == AVERROR_DECODER_NOT_FOUND ? "no decoder for the audio stream" : "no audio stream");
  CodecPtr dec(avcodec_alloc_context3(codec));
  if (!dec) throw_out_of_memory(path);
  avcodec_parameters_to_context(dec.get(), fmt->streams[si]->codecpar);
  if ((err = avcodec_open2(dec.get(), codec, nullptr)) < 0)
    throw FormatError(path, std::string("cannot open the ") + codec->name + " decoder: " + error_text(err));
  const int out_rate = opts.sample_rate > 0 ? opts.sample_rate : dec->sample_rate;
  const double max_seconds = opts.max_seconds > 0 ? opts.max_seconds : kMaxAudioSeconds;
  const size_t max_frames = static_cast<size_t>(max_seconds * out_rate) + 1;

  // The resampler's input as the stream now is. A stream may change its channel layout,
  // sample rate or sample format between frames (an MP3 going from stereo to mono, a
  // broadcast recording): the resampler is then flushed and set up again for the new
  // frames, which it would otherwise read with the old layout's planes.
  struct Input { AVChannelLayout layout{}; int rate = 0; int format = -1; };
  Input in_now;
  SwrPtr swr;
  int channels = 0;
  const auto set_up = [&](const AVChannelLayout& given, int rate, int format) {
    if (given.nb_channels <= 0 || given.nb_channels > 64)
      throw FormatError(path, "audio stream has " + std::to_string(given.nb_channels) + " channels");
    if (rate < kMinSampleRate || rate > kMaxSampleRate)
      throw FormatError(path, "unsupported sample rate " + std::to_string(rate) + " Hz (allowed " +
                                  std::to_string(kMinSampleRate) + ".." + std::to_string(kMaxSampleRate) + ")");
    av_channel_layout_uninit(&in_now.layout);
    if (given.order == AV_CHANNEL_ORDER_UNSPEC) av_channel_layout_default(&in_now.layout, given.nb_channels);
    else if (av_channel_layout_copy(&in_now.layout, &given) < 0) throw_out_of_memory(path);
    in_now.rate = rate, in_now.format = format;
    SwrContext* sraw = nullptr;
    int e = swr_alloc_set_opts2(&sraw, &in_now.layout, AV_SAMPLE_FMT_FLT, out_rate, &in_now.layout,
                                static_cast<AVSampleFormat>(format), rate, 0, nullptr);
    swr.reset(sraw);
    if (e < 0 || !swr || (e = swr_init(swr.get())) < 0) throw FormatError(path, "cannot set up resampling: " + error_text(e));
    channels = in_now.layout.nb_channels;
  };
  struct LayoutFree { AVChannelLayout* l; ~LayoutFree() { av_channel_layout_uninit(l); } } free_layout{&in_now.layout};
  set_up(dec->ch_layout, dec->sample_rate, dec->sample_fmt);

  MediaAudio out;
  out.sample_rate = out_rate;
  out.source_rate = dec->sample_rate;
  out.source_channels = channels;
  out.codec = codec->name;
  out.container = fmt->iformat->name;
  std::vector<float> buf;  // interleaved float from the resampler
  std::function<void(const AVFrame*)> convert = [&](const AVFrame* f) {
    if (f && (f->sample_rate != in_now.rate || f->format != in_now.format ||
              f->ch_layout.nb_channels != in_now.layout.nb_channels ||
              (f->ch_layout.order != AV_CHANNEL_ORDER_UNSPEC && av_channel_layout_compare(&f->ch_layout, &in_now.layout) != 0))) {
      convert(nullptr);  // what the old resampler still holds
      set_up(f->ch_layout, f->sample_rate, f->format);
    }
    const int in = f ? f->nb_samples : 0;
    const int cap = swr_get_out_samples(swr.get(), in) + 16;
    if (cap <= 0) throw FormatError(path, "resampling failed");
    buf.resize(size_t(cap) * size_t(channels));
    uint8_t* o = reinterpret_cast<uint8_t*>(buf.data());
    const int n = swr_convert(swr.get(), &o, cap, f ? const_cast<const uint8_t**>(f->extended_data) : nullptr, in);
    if (n < 0) throw FormatError(path, "resampling failed: " + error_text(n));
    if (out.samples.size() + size_t(n) > max_frames)
      throw_audio_too_long(path, max_seconds);
    for (int i = 0; i < n; ++i) {
      // librosa.to_mono: the mean over channels in float32 (sequential sum, then / channels).
      const float* frame = &buf[size_t(i) * size_t(channels)];
      float acc = 0.f;
      for (int c = 0; c < channels; ++c) acc += frame[c];
      const float v = acc / float(channels);
      if (!std::isfinite(v)) throw FormatError(path, "non-finite sample at frame " + std::to_string(out.samples.size()));
      out.samples.push_back(v);
    }
  };
  PacketPtr pkt(av_packet_alloc());
  FramePtr frame(av_frame_alloc());
  if (!pkt || !frame) throw_out_of_memory(path);
  auto drain = [&]() {
    for (;;) {
      const int r = avcodec_receive_frame(dec.get(), frame.get());
      if (r == AVERROR(EAGAIN) || r == AVERROR_EOF) return;
      if (r < 0) throw FormatError(path, "audio decoding failed: " + error_text(r));
      convert(frame.get());
      av_frame_unref(frame.get());
    }
  };
  for (;;) {
    const int r = av_read_frame(fmt.get(), pkt.get());
    if (r == AVERROR_EOF) break;
    if (r < 0) throw FormatError(path, "corrupt media file: " + error_text(r));
    if (pkt->stream_index == si) {
      const int s = avcodec_send_packet(dec.get(), pkt.get());
      av_packet_unref(pkt.get());
      if (s < 0 && s != AVERROR(EAGAIN)) throw FormatError(path, "corrupt audio packet: " + error_text(s));
      drain();
    } else {
      av_packet_unref(pkt.get());
    }
  }
  avcodec_send_packet(dec.get(), nullptr);
  drain();
  convert(nullptr);  // flush the resampler
  if (out.samples.empty()) throw FormatError(path, "the audio stream has no decodable samples");
  return out;
}

void write_media_audio(const std::string& path, const std::vector<int16_t>& interleaved, int channels,
                       int sample_rate, const std::string& codec_name, const std::string& container) {
  av_log_set_level(AV_LOG_ERROR);
  if (channels <= 0 || sample_rate <= 0 || interleaved.size() % size_t(channels))
    throw FormatError(path, "write_media_audio: bad channel count / sample count / rate");
  const AVCodec* enc = avcodec_find_encoder_by_name(codec_name.c_str());
  if (!enc) throw FormatError(path, "FFmpeg has no encoder " + codec_name);
  const AVOutputFormat* ofmt = container.empty() ? av_guess_format(nullptr, path.c_str(), nullptr)
                                                 : av_guess_format(container.c_str(), nullptr, nullptr);
  if (!ofmt) throw FormatError(path, "FFmpeg has no muxer for " + (container.empty() ? "this extension" : container));
  std::string tmp;
  ::close(create_temporary_beside(path, &tmp));
  struct TmpRemover {
    std::string* name;
    ~TmpRemover() {
      if (!name->empty()) ::unlink(name->c_str());
    }
  } remove_tmp{&tmp};
  AVFormatContext* oc = nullptr;
  int err = avformat_alloc_output_context2(&oc, ofmt, nullptr, tmp.c_str());
  if (err < 0 || !oc) throw FormatError(path, std::string("cannot set up the ") + ofmt->name + " muxer: " + error_text(err));
  struct OutCloser {
    AVFormatContext* oc;
    ~OutCloser() {
      if (oc->pb) avio_closep(&oc->pb);
      avformat_free_context(oc);
    }
  } oclose{oc};
  CodecPtr c(avcodec_alloc_context3(enc));
  AVStream* st = avformat_new_stream(oc, nullptr);
  if (!c || !st) throw FormatError(path, "out of memory while writing it");
  c->sample_rate = sample_rate;
  av_channel_layout_default(&c->ch_layout, channels);
  c->sample_fmt = enc->sample_fmts ? enc->sample_fmts[0] : AV_SAMPLE_FMT_S16;
  c->time_base = AVRational{1, sample_rate};
  c->bit_rate = 64000 * channels;
  if (oc->oformat->flags & AVFMT_GLOBALHEADER) c->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
  auto fail = [&](const std::string& what) { throw FormatError(path, what); };
  if ((err = avcodec_open2(c.get(), enc, nullptr)) < 0) fail("cannot open encoder " + codec_name + ": " + error_text(err));
  avcodec_parameters_from_context(st->codecpar, c.get());
  st->time_base = c->time_base;
  if ((err = avio_open(&oc->pb, tmp.c_str(), AVIO_FLAG_WRITE)) < 0) fail("cannot create " + tmp + ": " + error_text(err));
  if ((err = avformat_write_header(oc, nullptr)) < 0) fail("cannot write the container header: " + error_text(err));

  PacketPtr pkt(av_packet_alloc());
  auto pump = [&]() {
    for (;;) {
      const int r = avcodec_receive_packet(c.get(), pkt.get());
      if (r == AVERROR(EAGAIN) || r == AVERROR_EOF) return;
      if (r < 0) fail("encoding failed: " + error_text(r));
      av_packet_rescale_ts(pkt.get(), c->time_base, st->time_base);
      pkt->stream_index = st->index;
      if ((err = av_interleaved_write_frame(oc, pkt.get())) < 0) fail("cannot write packet: " + error_text(err));
    }
  };
  const int frame_size = c->frame_size > 0 ? c->frame_size : 1024;
  const size_t total = interleaved.size() / size_t(channels);
  FramePtr fr(av_frame_alloc());
  for (size_t at = 0; at < total; at += size_t(frame_size)) {
    // Encoders with fixed frames get full ones (zero-padded) unless they accept a short last frame.
    const bool fixed = c->frame_size > 0 && !(enc->capabilities & AV_CODEC_CAP_VARIABLE_FRAME_SIZE) &&
                       !(enc->capabilities & AV_CODEC_CAP_SMALL_LAST_FRAME);
    const size_t n = fixed ? size_t(frame_size) : std::min(size_t(frame_size), total - at);
    av_frame_unref(fr.get());
    fr->nb_samples = int(n);
    fr->format = c->sample_fmt;
    fr->sample_rate = sample_rate;
    av_channel_layout_copy(&fr->ch_layout, &c->ch_layout);
    if ((err = av_frame_get_buffer(fr.get(), 0)) < 0) fail("out of memory");
    for (size_t i = 0; i < n; ++i) {
      for (int ch = 0; ch < channels; ++ch) {
        const int16_t s = at + i < total ? interleaved[(at + i) * size_t(channels) + size_t(ch)] : 0;
        const size_t k = i * size_t(channels) + size_t(ch);
        switch (c->sample_fmt) {
          case AV_SAMPLE_FMT_S16: reinterpret_cast<int16_t*>(fr->data[0])[k] = s; break;
          case AV_SAMPLE_FMT_S16P: reinterpret_cast<int16_t*>(fr->extended_data[ch])[i] = s; break;
          case AV_SAMPLE_FMT_S32: reinterpret_cast<int32_t*>(fr->data[0])[k] = int32_t(s) * 65536; break;
          case AV_SAMPLE_FMT_S32P: reinterpret_cast<int32_t*>(fr->extended_data[ch])[i] = int32_t(s) * 65536; break;
          case AV_SAMPLE_FMT_FLT: reinterpret_cast<float*>(fr->data[0])[k] = s / 32768.f; break;
          case AV_SAMPLE_FMT_FLTP: reinterpret_cast<float*>(fr->extended_data[ch])[i] = s / 32768.f; break;
          default: fail(std::string("encoder sample format ") + av_get_sample_fmt_name(c->sample_fmt) + " not supported");
        }
      }
    }
    fr->pts = int64_t(at);
    if ((err = avcodec_send_frame(c.get(), fr.get())) < 0) fail("encoding failed: " + error_text(err));
    pump();
  }
  avcodec_send_frame(c.get(), nullptr);
  pump();
  if ((err = av_write_trailer(oc)) < 0) fail("cannot finish the container: " + error_text(err));
  avio_closep(&oc->pb);
  commit_temporary(tmp, path);
  tmp.clear();
}

}  // namespace codetalker::io
