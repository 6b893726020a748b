#include "codetalker/serve/animation_server.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include "../assets.h"
#include "../http_util.h"
#include "retarget_routes.h"
#include "route_util.h"
#include "codetalker/data/synth.h"
#include "codetalker/io/array.h"
#include "codetalker/runtime.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/npy.h"
#include "codetalker/export/gltf.h"
#include "codetalker/render/animation.h"
#include "codetalker/retarget.h"
#include "codetalker/rig/weights_file.h"
#include "codetalker/serve/secret.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace codetalker::serve {

namespace {

using Clock = std::chrono::steady_clock;

// At most `workers` animations run; at most `queue` wait. A request beyond both is refused at
// once (429) instead of waiting on a connection the client may time out.
class Admission {
 public:
  Admission(int workers, int queue) : workers_(std::max(1, workers)), queue_(std::max(0, queue)) {}
  bool enter() {
    std::unique_lock<std::mutex> lock(mutex_);
    if (running_ + waiting_ >= workers_ + queue_) return false;
    ++waiting_;
    free_.wait(lock, [&] { return running_ < workers_; });
    --waiting_;
    ++running_;
    return true;
  }
  void leave() {
    std::lock_guard<std::mutex> lock(mutex_);
    --running_;
    free_.notify_one();
  }
  std::pair<int, int> load() {
    std::lock_guard<std::mutex> lock(mutex_);
    return {running_, waiting_};
  }

 private:
  const int workers_, queue_;
  int running_ = 0, waiting_ = 0;
  std::mutex mutex_;
  std::condition_variable free_;
};

std::string iso_now() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t t = std::chrono::system_clock::to_time_t(now);
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000;
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[96];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(ms));
  return buf;
}

// `count` rows of `dim` floats as a JSON array of arrays.
json frames_array(const float* rows, int64_t count, int64_t dim) {
  json frames = json::array();
  for (int64_t t = 0; t < count; ++t) frames.push_back(std::vector<float>(rows + t * dim, rows + (t + 1) * dim));
  return frames;
}

// A live stream: one request at a time (409 otherwise), dropped after stream_idle_s.
struct StreamSession {
  Stream stream;
  // With a rig: every emitted frame is solved in order (whatever format a request asks), so the
  // weights follow the whole stream as `predict --rig` solves the whole clip.
  std::unique_ptr<character::Character::Stream> weights;
  std::mutex busy;
  Clock::time_point last_used = Clock::now();
  int64_t samples = 0;
  explicit StreamSession(Stream s) : stream(std::move(s)) {}
  // `rows`: frames of `dim` values just emitted -> their weights (K each; empty without a rig).
  std::vector<std::vector<float>> solve(const std::vector<float>& rows, int64_t dim) {
    std::vector<std::vector<float>> out;
    if (!weights || dim == 0) return out;
    for (size_t t = 0; t * static_cast<size_t>(dim) < rows.size(); ++t)
      out.push_back(weights->weights_next(rows.data() + t * static_cast<size_t>(dim)));
    return out;
  }
};

}  // namespace

struct AnimationServer::Impl {
  Animator model;
  Face face;
  AnimationServerOptions options;
  HttpServer http{"serve"};
  Admission admission;
  TempDir temp;
  std::mutex streams_mutex;
  std::map<std::string, std::shared_ptr<StreamSession>> streams;
  std::unique_ptr<RetargetRoutes> retarget_page;  // the landmark picker (/retarget)

  ~Impl() {
    http.stop();
    stop_reaper();
  }

  Impl(Animator m, Face f, AnimationServerOptions o)
      : model(std::move(m)), face(std::move(f)), options(std::move(o)), admission(options.workers, options.queue),
        temp(options.temp_dir) {
    if (static_cast<int64_t>(face.vertices.size()) != model.vertex_dim())
      throw Error("serve: the face has " + std::to_string(face.vertices.size() / 3) + " vertices, the model expects " +
                  std::to_string(model.vertex_dim() / 3));
    if (options.character && (!options.character->has_rig() || 3 * options.character->source_vertices() != model.vertex_dim()))
      throw Error("serve: the character must have a rig and be fitted to the model's face");
  }

  // format=arkit needs a rig.
  const character::Character& rig_character(const std::string& format) const {
    if (!options.character)
      throw HttpError{400, "format " + format + " answers a rig's weights: start the server with --rig RIG.glb"};
    return *options.character;
  }

  // ------------------------------------------------------------ request parsing

  StyleChoice style_of(const Request& req) const {
    StyleChoice s;
    s.condition = req.param("condition");
    if (s.condition.empty()) s.condition = model.conditions().empty() ? "" : model.conditions().front();
    s.condition2 = req.param("condition2");
    const auto& all = model.conditions();
    auto check = [&](const std::string& c) {
      if (std::find(all.begin(), all.end(), c) != all.end()) return;
      std::string list;
      for (const auto& a : all) list += (list.empty() ? "" : ", ") + a;
      throw HttpError{400, "unknown condition '" + utf8_prefix(c, 64) + "' (valid: " + list + ")"};
    };
    check(s.condition);
    if (!s.condition2.empty()) check(s.condition2);
    if (req.has_param("style_weight")) {
      const std::string w = req.param("style_weight");
      char* end = nullptr;
      s.weight = std::strtod(w.c_str(), &end);
      if (w.empty() || *end != '\0' || !(s.weight >= 0 && s.weight <= 1))
        throw HttpError{400, "style_weight must be a number in [0, 1], got '" + utf8_prefix(w, 32) + "'"};
      if (s.condition2.empty()) throw HttpError{400, "style_weight needs condition2"};
    }
    return s;
  }

  // The uploaded speech, decoded to 16 kHz mono, at most max_seconds long: the decoder stops
  // there, so a long (or lying) file costs no more than max_seconds of decoding.
  std::vector<float> decode_audio(const std::string& bytes, const std::string& filename) {
    if (bytes.empty()) throw HttpError{400, "no audio: the body (or the multipart part 'audio') is empty"};
    FileGuard f{temp.file(".audio")};
    write_bytes(f.path, bytes);
    const std::string what = filename.empty() ? "the uploaded audio" : "the uploaded audio '" + utf8_prefix(filename, 64) + "'";
    io::Audio decoded;
    try {
      decoded = io::read_audio(f.path, options.max_seconds);
    } catch (const io::AudioTooLong&) {
      throw HttpError{413, what + " is longer than the server's limit of " + std::to_string(options.max_seconds) + " s"};
    } catch (const Error& e) {
      throw HttpError{400, rename_source(e.what(), f.path, what)};
    }
    if (decoded.samples.size() > static_cast<size_t>(options.max_seconds * decoded.sample_rate))
      throw HttpError{413, what + " is longer than the server's limit of " + std::to_string(options.max_seconds) + " s"};
    std::vector<float> speech = io::resample(decoded.samples, decoded.sample_rate, 16000);
    if (static_cast<int64_t>(speech.size()) < model.min_samples())
      throw HttpError{400, what + " is too short: " + std::to_string(speech.size()) + " samples at 16 kHz, at least " +
                               std::to_string(model.min_samples()) + " give one frame"};
    return speech;
  }

  Face decode_template(const FormPart& part) {
    const std::string ext = fs::path(part.filename).extension().string();
    if (ext != ".npy" && ext != ".ply" && ext != ".obj")
      throw HttpError{400, "the part 'template' must be a .npy, .ply or .obj file (its filename says '" +
                               utf8_prefix(part.filename, 64) + "')"};
    FileGuard f{temp.file(ext)};
    write_bytes(f.path, part.content);
    Face t;
    try {
      t = load_face(f.path);
    } catch (const Error& e) {
      throw HttpError{400, rename_source(e.what(), f.path, "the uploaded template")};
    }
    if (static_cast<int64_t>(t.vertices.size()) != model.vertex_dim())
      throw HttpError{400, "the uploaded template has " + std::to_string(t.vertices.size() / 3) +
                               " vertices, the model animates " + std::to_string(model.vertex_dim() / 3)};
    if (ext == ".npy") t.faces = face.faces;  // same topology as the server's face
    return t;
  }

  // ------------------------------------------------------------ /v1/animate

  void animate(const Request& req, Response& res) {
    const BlasSection blas;  // the pool is parked when the last request ends
    check_params(req, {"condition", "condition2", "style_weight", "mode", "format", "csv"});
    const StyleChoice style = style_of(req);
    const std::string format = req.has_param("format") ? req.param("format") : "npy";
    if (format != "npy" && format != "json" && format != "glb" && format != "mp4" && format != "arkit")
      throw HttpError{400, "format must be npy, json, glb, mp4 or arkit, got '" + utf8_prefix(format, 32) + "'"};
    const std::string csv = req.param("csv");
    if (req.has_param("csv") && (format != "arkit" || (csv != "0" && csv != "1")))
      throw HttpError{400, "csv is 0 or 1, with format=arkit (the Live Link Face CSV)"};
    if (format == "arkit") rig_character(format);
    Animator run = model;
    if (req.has_param("mode")) {
      try {
        run = model.with_mode(parse_engine_mode(req.param("mode")));
      } catch (const Error& e) {
        throw HttpError{400, e.what()};
      }
    }
    // The media type decides how the body is read (compared case-insensitively, as RFC 9110 says).
    const std::string type = req.media_type();
    std::string audio_name;
    const std::string* audio_bytes = &req.body;
    const FormPart* template_part = nullptr;
    std::vector<FormPart> parts;
    if (type == "multipart/form-data") {
      parts = parse_multipart(req);
      audio_bytes = nullptr;
      for (const FormPart& p : parts) {
        if (p.name == "audio") {
          audio_bytes = &p.content;
          audio_name = p.filename;
        } else if (p.name == "template") template_part = &p;
        else throw HttpError{400, "unknown multipart part '" + utf8_prefix(p.name, 64) + "' (accepted: audio, template)"};
      }
      if (!audio_bytes) throw HttpError{400, "the multipart body has no part 'audio'"};
      if (template_part && format == "arkit")
        throw HttpError{400, "format arkit animates the server's rig, fitted to the server's face: send no 'template'"};
    } else if (!(type.empty() || type == "application/octet-stream" || type.rfind("audio/", 0) == 0 ||
                 type.rfind("video/", 0) == 0)) {
      throw HttpError{415, "the body must be an audio file or multipart/form-data, not '" + escape_text(utf8_prefix(type, 64)) +
                               "': send Content-Type: application/octet-stream (or audio/..., or multipart/form-data "
                               "with a part 'audio')"};
    }
    if ((format == "glb" || format == "mp4") && face.faces.empty() && !template_part)
      throw HttpError{400, "format " + format + " draws triangles: the server's face has none (start it with a .ply/.obj "
                           "--template) and the request sent none"};

    // The slot is held from decoding to the answer: decoding, the glb's PCA and the mp4's
    // rendering are work too, and a request waiting here holds no decoded audio yet.
    if (!admission.enter()) throw HttpError{429, "every worker is busy and the queue is full; retry later"};
    struct Leave {
      Admission& admission;
      ~Leave() { admission.leave(); }
    } leave{admission};
    const Face* tmpl = &face;
    Face uploaded;
    if (template_part) {
      uploaded = decode_template(*template_part);
      tmpl = &uploaded;
    }
    if ((format == "glb" || format == "mp4") && tmpl->faces.empty())
      throw HttpError{400, "format " + format + " draws triangles: the uploaded template has none"};
    const std::vector<float> speech = decode_audio(*audio_bytes, audio_name);
    const Animation a = run.animate(speech.data(), speech.size(), tmpl->vertices.data(), tmpl->vertices.size(), style);
    res.set_header("X-Frames", std::to_string(a.frames));
    res.set_header("X-Fps", std::to_string(a.fps));
    if (format == "npy") {
      const std::vector<uint8_t> b = io::npy_bytes(io::Array::from_floats(a.vertices, {a.frames, a.vertex_dim}));
      res.set_content(std::string(b.begin(), b.end()), "application/octet-stream");
    } else if (format == "json") {
      json j{{"fps", a.fps}, {"frames", a.frames}, {"vertex_dim", a.vertex_dim}};
      j["vertices"] = frames_array(a.vertices.data(), a.frames, a.vertex_dim);
      res.set_content(j.dump(), "application/json");
    } else if (format == "arkit") {
      const rig::Solution w = options.character->weights(a.vertices.data(), a.frames, a.vertex_dim, "the animation");
      if (csv == "1") res.set_content(rig::live_link_csv(w, a.fps), "text/csv");
      else res.set_content(rig::weights_json(w, a.fps), "application/json");
      res.set_header("X-Residual-Percent", std::to_string(w.report.residual_percent));
    } else if (format == "glb") {
      exporter::GlbInput in;
      in.base = tmpl->vertices;
      in.faces = tmpl->faces;
      in.frames = a.vertices.data();
      in.num_frames = a.frames;
      in.fps = a.fps;
      exporter::GlbStats stats;
      res.set_content(exporter::glb_bytes(in, &stats), "model/gltf-binary");
      res.set_header("X-Morph-Targets", std::to_string(stats.targets));
      res.set_header("X-Max-Error", std::to_string(stats.max_error));
    } else {
      FileGuard wav{temp.file(".wav")}, mp4{temp.file(".mp4")};
      io::write_wav(wav.path, speech, 16000);
      try {
        render::render_video(tmpl->faces, a.vertex_dim / 3, a.vertices.data(), a.frames, render_dataset(), wav.path,
                             mp4.path, /*quiet=*/true);
      } catch (const Error& e) {  // the request was fine: a failure here is the server's
        std::fprintf(stderr, "serve: rendering failed: %s\n", escape_text(e.what()).c_str());
        throw HttpError{500, "rendering the video failed"};
      }
      res.set_content(read_bytes(mp4.path), "video/mp4");
    }
    res.set_header("Cache-Control", "no-store");
  }

  // The camera and fps of the model's dataset (the synthetic faces use VOCASET's).
  render::Dataset render_dataset() const {
    try {
      return render::parse_dataset(model.dataset());
    } catch (const Error&) {
      return render::Dataset::Vocaset;
    }
  }

  // ------------------------------------------------------------ streams

  std::shared_ptr<StreamSession> find_stream(const std::string& id) {
    std::lock_guard<std::mutex> lock(streams_mutex);
    auto it = streams.find(id);
    if (it == streams.end()) throw HttpError{404, "unknown stream (finished, dropped after being idle, or never opened)"};
    return it->second;
  }

  void drop_idle_streams() {
    const auto now = Clock::now();
    std::lock_guard<std::mutex> lock(streams_mutex);
    for (auto it = streams.begin(); it != streams.end();) {
      const double idle = std::chrono::duration<double>(now - it->second->last_used).count();
      std::unique_lock<std::mutex> busy(it->second->busy, std::try_to_lock);
      if (busy.owns_lock() && idle > options.stream_idle_s) it = streams.erase(it);
      else ++it;
    }
  }

  void open_stream(const Request& req, Response& res) {
    const BlasSection blas;
    check_params(req, {"condition", "condition2", "style_weight"});
    const StyleChoice style = style_of(req);
    drop_idle_streams();
    Stream s = [&] {
      try {
        return model.stream(face.vertices.data(), face.vertices.size(), style);
      } catch (const Error& e) {
        throw HttpError{400, e.what()};
      }
    }();
    auto session = std::make_shared<StreamSession>(std::move(s));
    if (options.character) session->weights = std::make_unique<character::Character::Stream>(*options.character);
    const std::string id = random_hex(16);  // 128 bits from the OS: a stream's id is its only key
    {
      std::lock_guard<std::mutex> lock(streams_mutex);
      if (static_cast<int>(streams.size()) >= options.max_streams)
        throw HttpError{429, std::to_string(options.max_streams) + " streams are open already; finish one or retry later"};
      streams[id] = session;
    }
    send_json(res, 201,
              {{"id", id},
               {"fps", session->stream.fps()},
               {"vertex_dim", session->stream.vertex_dim()},
               {"latency_s", session->stream.latency_s()},
               {"sample_rate", 16000},
               {"format", "s16le"}});
  }

  void reply_frames(Response& res, const std::string& format, const std::vector<float>& rows, int64_t first,
                    int64_t dim, const std::vector<std::vector<float>>& weights) {
    const int64_t count = dim ? static_cast<int64_t>(rows.size()) / dim : 0;
    res.set_header("X-Frames", std::to_string(count));
    res.set_header("X-First-Frame", std::to_string(first));
    res.set_header("Cache-Control", "no-store");
    if (format == "arkit")
      res.set_content(json{{"first", first}, {"names", options.character->rig().names()}, {"weights", weights}}.dump(),
                      "application/json");
    else if (format == "json")
      res.set_content(json{{"first", first}, {"frames", frames_array(rows.data(), count, dim)}}.dump(), "application/json");
    else res.set_content(std::string(reinterpret_cast<const char*>(rows.data()), rows.size() * sizeof(float)),
                         "application/octet-stream");
  }

  std::string frames_format(const Request& req) {
    check_params(req, {"format"});
    const std::string f = req.has_param("format") ? req.param("format") : "raw";
    if (f != "raw" && f != "json" && f != "arkit")
      throw HttpError{400, "format must be raw, json or arkit, got '" + utf8_prefix(f, 32) + "'"};
    if (f == "arkit") rig_character(f);
    return f;
  }

  // The body arrives whole (the I/O layer reads it under its deadline and byte limit) and is
  // checked before any of it reaches the stream: a refused push leaves the stream as it was.
  void push_stream(const Request& req, Response& res, const std::string& id) {
    const BlasSection blas;
    const std::string format = frames_format(req);
    auto session = find_stream(id);
    std::unique_lock<std::mutex> busy(session->busy, std::try_to_lock);
    if (!busy.owns_lock()) throw HttpError{409, "the stream is busy with another request"};
    session->last_used = Clock::now();
    const std::string type = req.media_type();
    if (!(type.empty() || type == "application/octet-stream" || type.rfind("audio/", 0) == 0))
      throw HttpError{415, "stream audio is raw s16le PCM: send Content-Type: application/octet-stream"};
    const std::string& body = req.body;
    if (body.size() % 2) throw HttpError{400, "the PCM body has an odd number of bytes (s16le: 2 bytes a sample)"};
    const int64_t samples = static_cast<int64_t>(body.size() / 2);
    if (session->samples + samples > static_cast<int64_t>(options.max_seconds * 16000))
      throw HttpError{413, "the stream is longer than the server's limit of " + std::to_string(options.max_seconds) + " s"};
    const int64_t first = session->stream.frames_emitted();
    std::vector<float> pcm(static_cast<size_t>(samples));
    for (size_t i = 0; i < pcm.size(); ++i) {
      const auto lo = static_cast<uint8_t>(body[2 * i]), hi = static_cast<uint8_t>(body[2 * i + 1]);
      pcm[i] = static_cast<int16_t>(static_cast<uint16_t>(lo | (hi << 8))) / 32768.0f;
    }
    session->samples += samples;
    const std::vector<float> out = session->stream.push(pcm.data(), pcm.size());
    const auto weights = session->solve(out, session->stream.vertex_dim());
    session->last_used = Clock::now();
    reply_frames(res, format, out, first, session->stream.vertex_dim(), weights);
  }

  void finish_stream(const Request& req, Response& res, const std::string& id) {
    const BlasSection blas;
    const std::string format = frames_format(req);
    auto session = find_stream(id);
    std::unique_lock<std::mutex> busy(session->busy, std::try_to_lock);
    if (!busy.owns_lock()) throw HttpError{409, "the stream is busy with another request"};
    const int64_t first = session->stream.frames_emitted();
    std::vector<float> out;
    try {
      out = session->stream.finish();
    } catch (const Error& e) {
      close_stream(id);
      throw HttpError{400, e.what()};
    }
    close_stream(id);
    reply_frames(res, format, out, first, session->stream.vertex_dim(), session->solve(out, session->stream.vertex_dim()));
  }

  void close_stream(const std::string& id) {
    std::lock_guard<std::mutex> lock(streams_mutex);
    streams.erase(id);
  }

  // ------------------------------------------------------------ the viewer's first screen

  // The server's face at rest as a .glb (one frame, no motion): what the viewer shows at once.
  std::once_flag face_glb_once;
  std::string face_glb_bytes;
  const std::string& face_glb() {
    if (face.faces.empty()) throw HttpError{404, "the server's face has no triangles to draw (a .npy --template)"};
    std::call_once(face_glb_once, [&] {
      exporter::GlbInput in;
      in.base = face.vertices;
      in.faces = face.faces;
      in.frames = face.vertices.data();
      in.num_frames = 1;
      in.fps = model.fps();
      face_glb_bytes = exporter::glb_bytes(in, nullptr);
    });
    return face_glb_bytes;
  }

  // A sentence to animate with one click: eSpeak NG, as `codetalker demo` speaks.
  std::once_flag sample_once;
  std::string sample_wav_bytes;
  const std::string& sample_wav() {
    std::call_once(sample_once, [&] {
      data::synth::Voice v;
      v.name = "en+m3";
      const std::vector<float> speech = data::synth::synthesize("Speech driven facial animation.", v).samples;
      FileGuard f{temp.file(".wav")};
      io::write_wav(f.path, speech, 16000);
      sample_wav_bytes = read_bytes(f.path);
    });
    return sample_wav_bytes;
  }

  // ------------------------------------------------------------ routes

  json models_json() const {
    return {{"model", options.model_name.empty() ? model.dataset() : options.model_name},
            {"dataset", model.dataset()},
            {"fps", model.fps()},
            {"vertices", model.vertex_dim() / 3},
            {"vertex_dim", model.vertex_dim()},
            {"conditions", model.conditions()},
            {"mode", engine_mode_name(model.mode())},
            {"modes", {"exact", "cached", "window", "reference"}},
            {"min_samples", model.min_samples()},
            {"sample_rate", 16000},
            {"formats", options.character ? json{"npy", "json", "glb", "mp4", "arkit"} : json{"npy", "json", "glb", "mp4"}},
            {"rig", options.character ? json{{"file", fs::path(options.character->target_path()).filename().string()},
                                             {"mesh", options.character->target_mesh()},
                                             {"names", options.character->rig().names()}}
                                      : json(nullptr)},
            {"face_has_triangles", !face.faces.empty()},
            {"limits",
             {{"workers", options.workers},
              {"queue", options.queue},
              {"max_body", options.max_body},
              {"max_seconds", options.max_seconds},
              {"max_streams", options.max_streams}}}};
  }

  // Streams idle for stream_idle_s are dropped on a timer, not only when another is opened.
  void reap_idle_streams() {
    const auto period = std::chrono::duration<double>(std::clamp(options.stream_idle_s / 4, 0.05, 1.0));
    std::unique_lock<std::mutex> lock(reaper_mutex);
    while (!reaper_stop) {
      reaper_wake.wait_for(lock, period, [&] { return reaper_stop; });
      if (reaper_stop) break;
      lock.unlock();
      drop_idle_streams();
      lock.lock();
    }
  }
  void stop_reaper() {
    {
      std::lock_guard<std::mutex> lock(reaper_mutex);
      reaper_stop = true;
    }
    reaper_wake.notify_all();
    if (reaper.joinable()) reaper.join();
  }
  std::mutex reaper_mutex;
  std::condition_variable reaper_wake;
  bool reaper_stop = false;
  std::thread reaper;

  // The landmark picker's page and endpoints (retarget_routes.h): it picks on the face's triangles.
  void add_retarget_routes() {
    if (face.faces.empty()) return;
    RetargetContext rc;
    rc.face = &face;
    rc.temp_dir = options.temp_dir;
    rc.max_body = options.max_body;
    if (!options.landmarks_dir.empty())
      for (const auto& l : retarget::default_landmarks(options.landmarks_dir, static_cast<int64_t>(face.vertices.size() / 3)))
        rc.landmarks.emplace_back(l.name, l.source_vertex);
    rc.admitted = [this](const std::function<void()>& work) {
      if (!admission.enter()) throw HttpError{429, "every worker is busy and the queue is full; retry later"};
      struct Leave {
        Admission& admission;
        ~Leave() { admission.leave(); }
      } leave{admission};
      work();
    };
    rc.sample_animation = [this] {
      FileGuard wav{temp.file(".wav")};
      write_bytes(wav.path, sample_wav());
      const std::vector<float> speech = load_audio(wav.path);
      StyleChoice style;
      if (!model.conditions().empty()) style.condition = model.conditions().front();
      return model.animate(speech.data(), speech.size(), face.vertices.data(), face.vertices.size(), style);
    };
    retarget_page = std::make_unique<RetargetRoutes>(std::move(rc));
    retarget_page->add_to(http);
  }

  void routes() {
    // three.js's addons import the bare specifier 'three'; an import map would need an inline
    // script, which the Content-Security-Policy forbids: the addons get the module's URL instead.
    serve_embedded(http, viewer_files(), [](const std::string& name, std::string body) {
      if (name.rfind("three/addons/", 0) != 0) return body;
      const std::string from = "from 'three'", to = "from '/three/three.module.js'";
      for (size_t at = 0; (at = body.find(from, at)) != std::string::npos; at += to.size()) body.replace(at, from.size(), to);
      return body;
    });
    if (viewer_files().empty())
      http.get("/", [](const Request&, Response& res) {
        res.set_content("codetalker serve: this build has no web viewer (three.js was not found at build time: "
                        "run scripts/setup.sh, then rebuild). The API is at /v1/.\n", "text/plain");
      }, /*quick=*/true);
    add_retarget_routes();
    http.get("/healthz", [](const Request&, Response& res) { res.set_content("ok", "text/plain"); }, /*quick=*/true);
    http.get("/v1/models", [this](const Request&, Response& res) { send_json(res, 200, models_json()); }, true);
    http.get("/v1/status", [this](const Request&, Response& res) {
      const auto [running, waiting] = admission.load();
      size_t open;
      {
        std::lock_guard<std::mutex> lock(streams_mutex);
        open = streams.size();
      }
      send_json(res, 200, {{"running", running}, {"waiting", waiting}, {"streams", open}});
    }, /*quick=*/true);
    http.get("/v1/face.glb", [this](const Request&, Response& res) {
      res.set_header("Cache-Control", "no-cache");
      res.set_content(face_glb(), "model/gltf-binary");
    });
    http.get("/v1/sample.wav", [this](const Request&, Response& res) {
      res.set_header("Cache-Control", "no-cache");
      res.set_content(sample_wav(), "audio/wav");
    });
    http.post("/v1/animate", [this](const Request& req, Response& res) { guarded([&] { animate(req, res); }); });
    http.post("/v1/streams", [this](const Request& req, Response& res) { guarded([&] { open_stream(req, res); }); },
              /*max_body=*/1024);
    // A push's body is bounded by what a whole stream may hold.
    const size_t max_push = static_cast<size_t>(options.max_seconds * 16000) * 2 + 2;
    http.post(R"(/v1/streams/([0-9a-f]{32}))",
              [this](const Request& req, Response& res) { guarded([&] { push_stream(req, res, req.matches[0]); }); },
              max_push);
    http.post(R"(/v1/streams/([0-9a-f]{32})/finish)",
              [this](const Request& req, Response& res) { guarded([&] { finish_stream(req, res, req.matches[0]); }); },
              /*max_body=*/1024);
    http.del(R"(/v1/streams/([0-9a-f]{32}))", [this](const Request& req, Response& res) {
      guarded([&] {
        find_stream(req.matches[0]);
        close_stream(req.matches[0]);
        res.status = 204;
      });
    });

    HttpLimits limits;
    // Workers: every animation slot (running or queued: they wait in Admission), every stream,
    // and a few for the 429 answers themselves.
    limits.threads = options.workers + options.queue + options.max_streams + 4;
    limits.max_queued = 64;
    limits.max_body = options.max_body;
    limits.head_timeout_s = options.head_timeout_s;
    limits.body_timeout_s = options.body_timeout_s;
    limits.write_timeout_s = options.write_timeout_s;
    limits.max_connections = options.max_connections;
    limits.max_per_address = options.max_per_address;
    limits.allowed_hosts = options.allowed_hosts;
    limits.content_security_policy =
        "default-src 'self'; media-src 'self' blob:; img-src 'self' blob: data:; connect-src 'self' blob: data:; "
        "object-src 'none'; frame-ancestors 'none'";
    http.set_limits(limits);
    if (options.log) {
      auto log = options.log;
      // Every text a client chose is escaped (escape_text): the line is valid UTF-8 JSON with no
      // control characters, whatever was sent.
      http.set_logger([log](const Request& req, const Response& res, double ms) {
        json line{{"ts", iso_now()},
                  {"method", escape_text(req.method)},
                  {"path", escape_text(req.path.empty() ? req.target : req.path)},
                  {"status", res.status},
                  {"bytes_in", req.body.size()},
                  {"bytes_out", res.body.size()},
                  {"remote", req.remote_addr},
                  {"ms", std::round(ms * 10) / 10}};
        if (req.has_param("condition")) line["condition"] = escape_text(utf8_prefix(req.param("condition"), 64));
        if (req.has_param("format")) line["format"] = escape_text(utf8_prefix(req.param("format"), 16));
        log(line.dump(-1, ' ', false, json::error_handler_t::replace));
      });
    }
    reaper = std::thread([this] { reap_idle_streams(); });
  }
};

AnimationServer::AnimationServer(Animator model, Face face, AnimationServerOptions options)
    : impl_(std::make_unique<Impl>(std::move(model), std::move(face), std::move(options))) {
  impl_->routes();
}

AnimationServer::~AnimationServer() { stop(); }

int AnimationServer::bind() { return impl_->http.bind(impl_->options.host, impl_->options.port); }

void AnimationServer::run() {
  bind();
  impl_->http.run();
}

int AnimationServer::start() {
  bind();
  return impl_->http.start();
}

void AnimationServer::stop() {
  if (!impl_) return;
  impl_->http.stop();
  impl_->stop_reaper();
}

int AnimationServer::port() const { return impl_->http.port(); }

}  // namespace codetalker::serve
