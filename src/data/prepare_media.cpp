// Audio extraction from video containers and FLV fixtures, with FFmpeg's libraries.
extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/channel_layout.h>
#include <libavutil/opt.h>
#include <libswresample/swresample.h>
}

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <random>

#include <unistd.h>

#include "codetalker/data/prepare.h"
#include "codetalker/io/error.h"

namespace codetalker::data {

namespace {

std::string av_text(int err) {
  char buf[AV_ERROR_MAX_STRING_SIZE] = {0};
  av_strerror(err, buf, sizeof buf);
  return buf;
}

struct FormatInCloser {
  void operator()(AVFormatContext* c) const { avformat_close_input(&c); }
};
struct CodecCloser {
  void operator()(AVCodecContext* c) const { avcodec_free_context(&c); }
};
struct SwrCloser {
  void operator()(SwrContext* s) const { swr_free(&s); }
};
struct FrameCloser {
  void operator()(AVFrame* f) const { av_frame_free(&f); }
};
struct PacketCloser {
  void operator()(AVPacket* p) const { av_packet_free(&p); }
};

}  // namespace

DecodedAudio decode_audio(const std::string& path, int sample_rate) {
  av_log_set_level(AV_LOG_ERROR);
  AVFormatContext* raw = nullptr;
  int err = avformat_open_input(&raw, path.c_str(), nullptr, nullptr);
  if (err < 0) throw FormatError(path, "cannot open media file: " + av_text(err));
  std::unique_ptr<AVFormatContext, FormatInCloser> fmt(raw);
  if ((err = avformat_find_stream_info(fmt.get(), nullptr)) < 0)
    throw FormatError(path, "cannot read stream info: " + av_text(err));
  const AVCodec* codec = nullptr;
  const int si = av_find_best_stream(fmt.get(), AVMEDIA_TYPE_AUDIO, -1, -1, &codec, 0);
  if (si < 0 || !codec) throw FormatError(path, si == AVERROR_DECODER_NOT_FOUND ? "no decoder for the audio stream" : "no audio stream");
  std::unique_ptr<AVCodecContext, CodecCloser> dec(avcodec_alloc_context3(codec));
  if (!dec) throw Error("out of memory");
  avcodec_parameters_to_context(dec.get(), fmt->streams[si]->codecpar);
  if ((err = avcodec_open2(dec.get(), codec, nullptr)) < 0)
    throw FormatError(path, std::string("cannot open the ") + codec->name + " decoder: " + av_text(err));
  if (dec->sample_rate <= 0 || dec->ch_layout.nb_channels <= 0)
    throw FormatError(path, "audio stream has no sample rate or channels");
  AVChannelLayout layout;
  if (dec->ch_layout.order == AV_CHANNEL_ORDER_UNSPEC) {
    av_channel_layout_default(&layout, dec->ch_layout.nb_channels);
  } else {
    av_channel_layout_copy(&layout, &dec->ch_layout);
  }
  const int channels = layout.nb_channels;
  const int out_rate = sample_rate > 0 ? sample_rate : dec->sample_rate;
  SwrContext* sraw = nullptr;
  err = swr_alloc_set_opts2(&sraw, &layout, AV_SAMPLE_FMT_FLT, out_rate, &layout, dec->sample_fmt,
                            dec->sample_rate, 0, nullptr);
  av_channel_layout_uninit(&layout);
  std::unique_ptr<SwrContext, SwrCloser> swr(sraw);
  if (err < 0 || !swr || (err = swr_init(swr.get())) < 0) throw FormatError(path, "cannot set up resampling: " + av_text(err));

  DecodedAudio out;
  out.sample_rate = out_rate;
  out.source_rate = dec->sample_rate;
  out.source_channels = channels;
  out.codec = codec->name;
  std::vector<float> buf;  // interleaved float
  std::vector<float> all;
  auto convert = [&](const AVFrame* f) {
    const int in = f ? f->nb_samples : 0;
    const int cap = swr_get_out_samples(swr.get(), in) + 16;
    buf.resize(size_t(cap) * size_t(channels));
    uint8_t* o = reinterpret_cast<uint8_t*>(buf.data());
    const int n = swr_convert(swr.get(), &o, cap, f ? const_cast<const uint8_t**>(f->extended_data) : nullptr, in);
    if (n < 0) throw FormatError(path, "resampling failed: " + av_text(n));
    all.insert(all.end(), buf.begin(), buf.begin() + size_t(n) * size_t(channels));
    if (all.size() > size_t(channels) * size_t(out_rate) * 4 * 3600)
      throw FormatError(path, "audio longer than 4 hours");
  };
  std::unique_ptr<AVPacket, PacketCloser> pkt(av_packet_alloc());
  std::unique_ptr<AVFrame, FrameCloser> frame(av_frame_alloc());
  auto drain = [&]() {
    for (;;) {
      const int r = avcodec_receive_frame(dec.get(), frame.get());
      if (r == AVERROR(EAGAIN) || r == AVERROR_EOF) return;
      if (r < 0) throw FormatError(path, "audio decoding failed: " + av_text(r));
      convert(frame.get());
      av_frame_unref(frame.get());
    }
  };
  for (;;) {
    const int r = av_read_frame(fmt.get(), pkt.get());
    if (r == AVERROR_EOF) break;
    if (r < 0) throw FormatError(path, "corrupt media file: " + av_text(r));
    if (pkt->stream_index == si) {
      const int s = avcodec_send_packet(dec.get(), pkt.get());
      av_packet_unref(pkt.get());
      if (s < 0 && s != AVERROR(EAGAIN)) throw FormatError(path, "corrupt audio packet: " + av_text(s));
      drain();
    } else {
      av_packet_unref(pkt.get());
    }
  }
  avcodec_send_packet(dec.get(), nullptr);
  drain();
  convert(nullptr);  // flush the resampler

  const size_t frames = all.size() / size_t(channels);
  out.samples.resize(frames);
  for (size_t i = 0; i < frames; ++i) {
    float acc = 0.f;
    for (int c = 0; c < channels; ++c) acc += all[i * size_t(channels) + size_t(c)];
    const double x = std::nearbyint(double(acc / float(channels)) * 32768.0);
    out.samples[i] = int16_t(std::clamp(x, -32768.0, 32767.0));
  }
  return out;
}

void write_audio_flv(const std::string& path, const std::vector<int16_t>& interleaved, int channels,
                     int sample_rate, const std::string& codec_name) {
  av_log_set_level(AV_LOG_ERROR);
  if (channels <= 0 || sample_rate <= 0 || interleaved.size() % size_t(channels))
    throw Error("write_audio_flv: bad channel count / sample count / rate");
  const AVCodec* enc = avcodec_find_encoder_by_name(codec_name.c_str());
  if (!enc) throw Error("write_audio_flv: FFmpeg has no encoder " + codec_name);
  std::random_device rd;
  const std::string tmp = path + ".tmp" + std::to_string(::getpid()) + "_" + std::to_string(rd() % 1000000);
  AVFormatContext* oc = nullptr;
  int err = avformat_alloc_output_context2(&oc, nullptr, "flv", tmp.c_str());
  if (err < 0 || !oc) throw Error("write_audio_flv: no FLV muxer: " + av_text(err));
  struct OutCloser {
    AVFormatContext* oc;
    ~OutCloser() {
      if (oc->pb) avio_closep(&oc->pb);
      avformat_free_context(oc);
    }
  } oclose{oc};
  std::unique_ptr<AVCodecContext, CodecCloser> c(avcodec_alloc_context3(enc));
  AVStream* st = avformat_new_stream(oc, nullptr);
  if (!c || !st) throw Error("out of memory");
  c->sample_rate = sample_rate;
  av_channel_layout_default(&c->ch_layout, channels);
  c->sample_fmt = enc->sample_fmts ? enc->sample_fmts[0] : AV_SAMPLE_FMT_S16;
  c->time_base = AVRational{1, sample_rate};
  c->bit_rate = 64000 * channels;
  if (oc->oformat->flags & AVFMT_GLOBALHEADER) c->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
  auto fail = [&](const std::string& what) {
    std::remove(tmp.c_str());
    throw FormatError(path, what);
  };
  if ((err = avcodec_open2(c.get(), enc, nullptr)) < 0) fail("cannot open encoder " + codec_name + ": " + av_text(err));
  avcodec_parameters_from_context(st->codecpar, c.get());
  st->time_base = c->time_base;
  if ((err = avio_open(&oc->pb, tmp.c_str(), AVIO_FLAG_WRITE)) < 0) fail("cannot create " + tmp + ": " + av_text(err));
  if ((err = avformat_write_header(oc, nullptr)) < 0) fail("cannot write FLV header: " + av_text(err));

  std::unique_ptr<AVPacket, PacketCloser> pkt(av_packet_alloc());
  auto pump = [&]() {
    for (;;) {
      const int r = avcodec_receive_packet(c.get(), pkt.get());
      if (r == AVERROR(EAGAIN) || r == AVERROR_EOF) return;
      if (r < 0) fail("encoding failed: " + av_text(r));
      av_packet_rescale_ts(pkt.get(), c->time_base, st->time_base);
      pkt->stream_index = st->index;
      if ((err = av_interleaved_write_frame(oc, pkt.get())) < 0) fail("cannot write packet: " + av_text(err));
    }
  };
  const int frame_size = c->frame_size > 0 ? c->frame_size : 1024;
  const size_t total = interleaved.size() / size_t(channels);
  std::unique_ptr<AVFrame, FrameCloser> fr(av_frame_alloc());
  for (size_t at = 0; at < total; at += size_t(frame_size)) {
    const bool fixed = c->frame_size > 0 && !(enc->capabilities & AV_CODEC_CAP_VARIABLE_FRAME_SIZE);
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
        switch (c->sample_fmt) {
          case AV_SAMPLE_FMT_S16: reinterpret_cast<int16_t*>(fr->data[0])[i * size_t(channels) + size_t(ch)] = s; break;
          case AV_SAMPLE_FMT_S16P: reinterpret_cast<int16_t*>(fr->extended_data[ch])[i] = s; break;
          case AV_SAMPLE_FMT_FLT: reinterpret_cast<float*>(fr->data[0])[i * size_t(channels) + size_t(ch)] = s / 32768.f; break;
          case AV_SAMPLE_FMT_FLTP: reinterpret_cast<float*>(fr->extended_data[ch])[i] = s / 32768.f; break;
          default: fail(std::string("encoder sample format ") + av_get_sample_fmt_name(c->sample_fmt) + " not supported");
        }
      }
    }
    fr->pts = int64_t(at);
    if ((err = avcodec_send_frame(c.get(), fr.get())) < 0) fail("encoding failed: " + av_text(err));
    pump();
  }
  avcodec_send_frame(c.get(), nullptr);
  pump();
  if ((err = av_write_trailer(oc)) < 0) fail("cannot finish FLV: " + av_text(err));
  avio_closep(&oc->pb);
  if (std::rename(tmp.c_str(), path.c_str()) != 0) fail("cannot rename temporary file into place");
}

}  // namespace codetalker::data
