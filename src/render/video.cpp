// H.264 + AAC encoding and probing with libavformat/libavcodec; see video.h.
#include "codetalker/render/video.h"

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/channel_layout.h>
#include <libavutil/imgutils.h>
#include <libavutil/opt.h>
#include <libswscale/swscale.h>
}

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "io/libav.h"

namespace codetalker::render {

using io::libav::error_text;
using io::libav::FramePtr;
using io::libav::PacketPtr;

struct VideoWriter::Impl {
  std::string path, tmp_path;
  VideoOptions opt;
  AVFormatContext* oc = nullptr;
  AVCodecContext* venc = nullptr;
  AVCodecContext* aenc = nullptr;
  AVStream* vst = nullptr;
  AVStream* ast = nullptr;
  SwsContext* sws = nullptr;
  FramePtr vframe, aframe;
  PacketPtr pkt;
  std::vector<float> audio;  // at the encoder rate, exactly the video duration
  int64_t audio_pos = 0;     // samples sent to the encoder
  int64_t frames = 0;
  int64_t adjustment = 0;
  int audio_rate = 0;
  bool header_written = false, finished = false;

  ~Impl() {
    if (oc) {
      if (oc->pb) avio_closep(&oc->pb);
      avformat_free_context(oc);
    }
    avcodec_free_context(&venc);
    avcodec_free_context(&aenc);
    sws_freeContext(sws);
    if (!finished && !tmp_path.empty()) std::remove(tmp_path.c_str());
  }

  void drain(AVCodecContext* enc, AVStream* st) {
    for (;;) {
      int r = avcodec_receive_packet(enc, pkt.get());
      if (r == AVERROR(EAGAIN) || r == AVERROR_EOF) return;
      if (r < 0) throw FormatError(path, "encoding failed: " + error_text(r));
      av_packet_rescale_ts(pkt.get(), enc->time_base, st->time_base);
      pkt->stream_index = st->index;
      r = av_interleaved_write_frame(oc, pkt.get());
      if (r < 0) throw FormatError(path, "writing a packet failed: " + error_text(r));
    }
  }

  void send(AVCodecContext* enc, AVStream* st, AVFrame* frame) {
    int r = avcodec_send_frame(enc, frame);
    if (r < 0) throw FormatError(path, "encoder refused a frame: " + error_text(r));
    drain(enc, st);
  }

  // Encodes audio up to sample `until` (clamped to the clip).
  void encode_audio_until(int64_t until) {
    if (!aenc) return;
    until = std::min<int64_t>(until, int64_t(audio.size()));
    const int n = aenc->frame_size > 0 ? aenc->frame_size : 1024;
    while (audio_pos < until) {
      const int64_t left = int64_t(audio.size()) - audio_pos;
      const int count = int(std::min<int64_t>(n, left));
      // Only full frames except the very last one.
      if (count < n && audio_pos + count < int64_t(audio.size())) break;
      int r = av_frame_make_writable(aframe.get());
      if (r < 0) throw Error("audio frame: " + error_text(r));
      aframe->nb_samples = count;
      std::copy(audio.begin() + audio_pos, audio.begin() + audio_pos + count,
                reinterpret_cast<float*>(aframe->data[0]));
      aframe->pts = audio_pos;
      audio_pos += count;
      send(aenc, ast, aframe.get());
    }
  }
};

VideoWriter::VideoWriter(const std::string& path, const VideoOptions& o) : impl_(new Impl) {
  Impl& m = *impl_;
  m.path = path;
  m.opt = o;
  if (o.width <= 0 || o.height <= 0 || o.width % 2 || o.height % 2)
    throw FormatError(path, "video size " + std::to_string(o.width) + "x" +
                                std::to_string(o.height) + " must be positive and even");
  if (o.fps <= 0 || o.fps > 1000) throw FormatError(path, "fps must be in [1, 1000]");

  // libx264/aac print statistics at INFO level; keep only errors.
  if (av_log_get_level() > AV_LOG_ERROR) av_log_set_level(AV_LOG_ERROR);
  int r = avformat_alloc_output_context2(&m.oc, nullptr, nullptr, path.c_str());
  if (r < 0 || !m.oc)
    throw FormatError(path, "no container format for this file name (use .mp4): " + error_text(r));

  // ---- video: H.264 yuv420p ----
  const AVCodec* vcodec = avcodec_find_encoder_by_name("libx264");
  if (!vcodec) vcodec = avcodec_find_encoder(AV_CODEC_ID_H264);
  if (!vcodec)
    throw Error("no H.264 encoder in libavcodec (Debian's libavcodec59 links libx264)");
  m.vst = avformat_new_stream(m.oc, nullptr);
  m.venc = avcodec_alloc_context3(vcodec);
  if (!m.vst || !m.venc) throw Error("out of memory creating the video stream");
  m.venc->width = o.width;
  m.venc->height = o.height;
  m.venc->pix_fmt = AV_PIX_FMT_YUV420P;
  m.venc->time_base = AVRational{1, o.fps};
  m.venc->framerate = AVRational{o.fps, 1};
  m.venc->gop_size = 10 * o.fps;
  m.venc->thread_count = 0;
  if (m.oc->oformat->flags & AVFMT_GLOBALHEADER) m.venc->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
  if (std::string(vcodec->name) == "libx264") {
    av_opt_set(m.venc->priv_data, "preset", o.preset.c_str(), 0);
    av_opt_set(m.venc->priv_data, "crf", std::to_string(o.crf).c_str(), 0);
  }
  r = avcodec_open2(m.venc, vcodec, nullptr);
  if (r < 0) throw Error(std::string("cannot open the ") + vcodec->name + " encoder: " + error_text(r));
  avcodec_parameters_from_context(m.vst->codecpar, m.venc);
  m.vst->time_base = m.venc->time_base;
  m.vst->avg_frame_rate = m.venc->framerate;

  m.vframe.reset(av_frame_alloc());
  m.pkt.reset(av_packet_alloc());
  m.vframe->format = AV_PIX_FMT_YUV420P;
  m.vframe->width = o.width;
  m.vframe->height = o.height;
  if (av_frame_get_buffer(m.vframe.get(), 0) < 0) throw Error("out of memory (video frame)");
  m.sws = sws_getContext(o.width, o.height, AV_PIX_FMT_RGB24, o.width, o.height,
                         AV_PIX_FMT_YUV420P, SWS_BILINEAR, nullptr, nullptr, nullptr);
  if (!m.sws) throw Error("swscale cannot convert RGB24 to yuv420p");

  // ---- audio: AAC, fitted to the video duration ----
  if (!o.audio.empty()) {
    if (o.audio_sample_rate < io::kMinSampleRate || o.audio_sample_rate > io::kMaxSampleRate)
      throw Error("audio sample rate " + std::to_string(o.audio_sample_rate) + " out of range");
    if (o.num_frames <= 0) throw Error("VideoOptions.num_frames is needed to fit the audio");
    const AVCodec* acodec = avcodec_find_encoder(AV_CODEC_ID_AAC);
    if (!acodec) throw Error("no AAC encoder in libavcodec");
    // The input rate when AAC has it, else the next supported rate up
    // (22000 Hz -> 22050), else the highest.
    int rate = o.audio_sample_rate;
    if (acodec->supported_samplerates) {
      int up = 0, best = 0;
      for (const int* p = acodec->supported_samplerates; *p; ++p) {
        best = std::max(best, *p);
        if (*p >= o.audio_sample_rate && (up == 0 || *p < up)) up = *p;
      }
      rate = up ? up : best;
    }
    m.audio_rate = rate;
    const int64_t target_in =
        std::llround(double(o.num_frames) * o.audio_sample_rate / double(o.fps));
    m.adjustment = target_in - int64_t(o.audio.size());
    m.audio = io::resample(o.audio, o.audio_sample_rate, rate);
    const int64_t target_out = std::llround(double(o.num_frames) * rate / double(o.fps));
    m.audio.resize(size_t(target_out), 0.0f);  // pad with silence or cut

    m.ast = avformat_new_stream(m.oc, nullptr);
    m.aenc = avcodec_alloc_context3(acodec);
    if (!m.ast || !m.aenc) throw Error("out of memory creating the audio stream");
    m.aenc->sample_fmt = AV_SAMPLE_FMT_FLTP;
    m.aenc->sample_rate = rate;
    av_channel_layout_default(&m.aenc->ch_layout, 1);
    m.aenc->bit_rate = o.audio_bitrate;
    m.aenc->time_base = AVRational{1, rate};
    if (m.oc->oformat->flags & AVFMT_GLOBALHEADER) m.aenc->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
    r = avcodec_open2(m.aenc, acodec, nullptr);
    if (r < 0) throw Error("cannot open the AAC encoder: " + error_text(r));
    avcodec_parameters_from_context(m.ast->codecpar, m.aenc);
    m.ast->time_base = m.aenc->time_base;
    m.aframe.reset(av_frame_alloc());
    m.aframe->format = AV_SAMPLE_FMT_FLTP;
    m.aframe->sample_rate = rate;
    av_channel_layout_copy(&m.aframe->ch_layout, &m.aenc->ch_layout);
    m.aframe->nb_samples = m.aenc->frame_size > 0 ? m.aenc->frame_size : 1024;
    if (av_frame_get_buffer(m.aframe.get(), 0) < 0) throw Error("out of memory (audio frame)");
  }

  // ---- temporary file next to `path` ----
  namespace fs = std::filesystem;
  const fs::path target(path);
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  m.tmp_path = (dir / ("." + target.filename().string() + ".tmp-" + std::to_string(getpid())))
                   .string();
  // The mp4 muxer reopens oc->url for +faststart: point it at the temporary.
  av_freep(&m.oc->url);
  m.oc->url = av_strdup(m.tmp_path.c_str());
  r = avio_open(&m.oc->pb, m.tmp_path.c_str(), AVIO_FLAG_WRITE);
  if (r < 0) {
    m.tmp_path.clear();
    throw FormatError(path, "cannot open for writing: " + error_text(r));
  }
  AVDictionary* mux_opts = nullptr;
  if (std::string(m.oc->oformat->name).find("mp4") != std::string::npos)
    av_dict_set(&mux_opts, "movflags", "+faststart", 0);
  r = avformat_write_header(m.oc, &mux_opts);
  av_dict_free(&mux_opts);
  if (r < 0) throw FormatError(path, "cannot write the container header: " + error_text(r));
  m.header_written = true;
}

VideoWriter::~VideoWriter() = default;

void VideoWriter::write_frame(const uint8_t* rgb, int stride) {
  Impl& m = *impl_;
  if (m.finished) throw Error("VideoWriter: write_frame after finish");
  int r = av_frame_make_writable(m.vframe.get());
  if (r < 0) throw Error("video frame: " + error_text(r));
  const uint8_t* src[1] = {rgb};
  const int src_stride[1] = {stride};
  sws_scale(m.sws, src, src_stride, 0, m.opt.height, m.vframe->data, m.vframe->linesize);
  m.vframe->pts = m.frames;
  m.send(m.venc, m.vst, m.vframe.get());
  ++m.frames;
  if (m.aenc) m.encode_audio_until(std::llround(double(m.frames) * m.audio_rate / m.opt.fps));
}

void VideoWriter::write_frame(const Image& image) {
  if (image.width != impl_->opt.width || image.height != impl_->opt.height)
    throw Error("VideoWriter: frame is " + std::to_string(image.width) + "x" +
                std::to_string(image.height) + ", video is " + std::to_string(impl_->opt.width) +
                "x" + std::to_string(impl_->opt.height));
  write_frame(image.rgb.data(), image.width * 3);
}

void VideoWriter::finish() {
  Impl& m = *impl_;
  if (m.finished) return;
  if (m.frames == 0) throw FormatError(m.path, "no frames were written");
  if (m.aenc) {
    m.encode_audio_until(int64_t(m.audio.size()));
    m.send(m.aenc, m.ast, nullptr);
  }
  m.send(m.venc, m.vst, nullptr);
  int r = av_write_trailer(m.oc);
  if (r < 0) throw FormatError(m.path, "cannot finish the container: " + error_text(r));
  r = avio_closep(&m.oc->pb);
  if (r < 0) throw FormatError(m.path, "closing failed: " + error_text(r));
  std::error_code ec;
  std::filesystem::rename(m.tmp_path, m.path, ec);
  if (ec) throw FormatError(m.path, "cannot move the finished video into place: " + ec.message());
  m.finished = true;
}

int64_t VideoWriter::frames_written() const { return impl_->frames; }
int64_t VideoWriter::audio_adjustment() const { return impl_->adjustment; }
int VideoWriter::audio_output_rate() const { return impl_->audio_rate; }

// ---------------------------------------------------------------- probing

VideoProbe probe_video(const std::string& path) {
  VideoProbe p;
  AVFormatContext* ic = nullptr;
  int r = avformat_open_input(&ic, path.c_str(), nullptr, nullptr);
  if (r < 0) throw FormatError(path, "cannot open as a video: " + error_text(r));
  std::unique_ptr<AVFormatContext*, void (*)(AVFormatContext**)> guard(&ic, avformat_close_input);
  if ((r = avformat_find_stream_info(ic, nullptr)) < 0)
    throw FormatError(path, "no stream info: " + error_text(r));
  if (ic->duration > 0) p.duration_seconds = double(ic->duration) / AV_TIME_BASE;
  const int vi = av_find_best_stream(ic, AVMEDIA_TYPE_VIDEO, -1, -1, nullptr, 0);
  const int ai = av_find_best_stream(ic, AVMEDIA_TYPE_AUDIO, -1, -1, nullptr, 0);
  if (vi < 0) throw FormatError(path, "no video stream");
  auto open_decoder = [&](int index) {
    AVStream* st = ic->streams[index];
    const AVCodec* dec = avcodec_find_decoder(st->codecpar->codec_id);
    if (!dec) throw FormatError(path, "no decoder for stream " + std::to_string(index));
    AVCodecContext* ctx = avcodec_alloc_context3(dec);
    avcodec_parameters_to_context(ctx, st->codecpar);
    ctx->pkt_timebase = st->time_base;
    if (avcodec_open2(ctx, dec, nullptr) < 0)
      throw FormatError(path, "cannot open the decoder for stream " + std::to_string(index));
    return ctx;
  };
  AVCodecContext* vdec = open_decoder(vi);
  AVCodecContext* adec = ai >= 0 ? open_decoder(ai) : nullptr;
  AVStream* vst = ic->streams[vi];
  p.width = vst->codecpar->width;
  p.height = vst->codecpar->height;
  p.fps = av_q2d(vst->avg_frame_rate);
  p.video_codec = avcodec_get_name(vst->codecpar->codec_id);
  const char* pf = av_get_pix_fmt_name(AVPixelFormat(vst->codecpar->format));
  p.pixel_format = pf ? pf : "?";
  if (adec) {
    p.has_audio = true;
    p.audio_codec = avcodec_get_name(ic->streams[ai]->codecpar->codec_id);
    p.audio_sample_rate = ic->streams[ai]->codecpar->sample_rate;
  }
  PacketPtr pkt(av_packet_alloc());
  FramePtr frame(av_frame_alloc());
  SwsContext* sws = nullptr;
  auto receive = [&](AVCodecContext* ctx, bool video) {
    while (avcodec_receive_frame(ctx, frame.get()) == 0) {
      if (video) {
        if (p.video_frames == 0) {
          sws = sws_getContext(frame->width, frame->height, AVPixelFormat(frame->format),
                               frame->width, frame->height, AV_PIX_FMT_RGB24, SWS_BILINEAR,
                               nullptr, nullptr, nullptr);
          p.first_frame_rgb.resize(size_t(frame->width) * frame->height * 3);
          uint8_t* dst[1] = {p.first_frame_rgb.data()};
          int dst_stride[1] = {frame->width * 3};
          if (sws)
            sws_scale(sws, frame->data, frame->linesize, 0, frame->height, dst, dst_stride);
        }
        ++p.video_frames;
      } else {
        p.audio_samples += frame->nb_samples;
      }
      av_frame_unref(frame.get());
    }
  };
  while (av_read_frame(ic, pkt.get()) >= 0) {
    if (pkt->stream_index == vi) {
      avcodec_send_packet(vdec, pkt.get());
      receive(vdec, true);
    } else if (adec && pkt->stream_index == ai) {
      avcodec_send_packet(adec, pkt.get());
      receive(adec, false);
    }
    av_packet_unref(pkt.get());
  }
  avcodec_send_packet(vdec, nullptr);
  receive(vdec, true);
  if (adec) {
    avcodec_send_packet(adec, nullptr);
    receive(adec, false);
    p.audio_seconds = double(p.audio_samples) / p.audio_sample_rate;
  }
  sws_freeContext(sws);
  avcodec_free_context(&vdec);
  avcodec_free_context(&adec);
  return p;
}

}  // namespace codetalker::render
