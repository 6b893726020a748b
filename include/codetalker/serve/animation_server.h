// `codetalker serve`: speech in, face animation out, over HTTP (src/serve/http_util.h). One loaded
// Animator shared by a bounded pool of workers; a thin layer over the public API.
//
//   GET  /healthz                       200 "ok"
//   GET  /v1/models                     {"model", "dataset", "fps", "vertices", "vertex_dim", "conditions", "modes",
//                                        "min_samples", "sample_rate", "formats", "limits"}
//   GET  /v1/status                     {"running", "waiting", "streams"}: the load now
//   GET  /v1/face.glb                   the server's face at rest (404 when it has no triangles)
//   GET  /v1/sample.wav                 a spoken sentence (eSpeak NG) to animate with one click
//   POST /v1/animate?condition=X[&condition2=Y&style_weight=W][&mode=exact|cached|window|reference]
//                   [&format=npy|json|glb|mp4|arkit][&csv=1]
//        body: the audio file (any format load_audio reads), or multipart/form-data with the
//        part `audio` and optionally `template` (.npy/.ply/.obj, the neutral face to animate)
//        → npy (default): float32 (T, V*3), template included; json: {"fps", "frames",
//          "vertex_dim", "vertices": [[...], ...]}; glb: glTF 2.0 with morph targets; mp4: video
//          with the speech; arkit (a server started with a rig): the rig's weights per frame as
//          `rig solve` writes them, {"fps", "names", "weights", "arkit", ...}, or with csv=1 the
//          Live Link Face CSV (include/codetalker/rig/weights_file.h)
//   Streaming over plain HTTP requests, 16 kHz mono s16le PCM in:
//   POST   /v1/streams?condition=X[&condition2=Y&style_weight=W]   201 {"id", "fps", "vertex_dim",
//                                                                      "latency_s", "sample_rate"}
//   POST   /v1/streams/<id>[?format=raw|json|arkit]   body: PCM (any length up to the stream's max_seconds,
//          chunked upload allowed; checked whole before any of it is fed) → the frames it completed: raw = float32 rows of
//          vertex_dim values (header X-Frames: count, X-First-Frame: index), json = {"first", "frames"}, arkit (with a rig) = {"first", "names", "weights": [[K] per frame]}
//   POST   /v1/streams/<id>/finish[?format=…]   the remaining frames; the stream is closed
//   DELETE /v1/streams/<id>                     204, the stream is dropped
//   GET    /                                    the web viewer (plays a .glb with its audio; records
//                                               the microphone to /v1/animate), when built with it
//   GET    /retarget, /v1/retarget/...          the landmark picker and its endpoints (a mesh read as the
//                                               fit reads it, a fit, a FIT applied to the sample sentence;
//                                               src/serve/animation/retarget_routes.h), when the face has triangles
// Errors are {"error": "..."}: 400 bad parameter / undecodable audio / unknown condition (the
// message lists the valid ones) / text that is not UTF-8 / a parameter or part given twice /
// ambiguous framing, 403 a cross-origin change or a Host name not allowed, 404 unknown stream,
// 409 stream busy, 413 body over max_body or audio over max_seconds, 415 wrong content type,
// 429 every worker and queue slot busy (or max_streams open), 431 headers too large, 500
// internal, 503 too many connections or requests queued.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "codetalker/character.h"
#include "codetalker/codetalker.h"

namespace codetalker::serve {

struct AnimationServerOptions {
  std::string host = "127.0.0.1";
  int port = 8080;            // 0 = any free port (see AnimationServer::port)
  int workers = 1;            // animations computed at once
  int queue = 16;             // animations waiting for a worker; beyond: 429 at once
  size_t max_body = 20u << 20;  // bytes of a request body (413 beyond)
  double max_seconds = 120;   // seconds of speech per request or stream (413 beyond)
  int max_streams = 8;        // open streaming sessions (429 beyond)
  double stream_idle_s = 60;  // a stream without requests for this long is dropped
  // Deadlines: the whole request head, then the whole body, must arrive within these (a slow
  // client is dropped, never holding a worker); the answer must be taken within write_timeout_s.
  double head_timeout_s = 10, body_timeout_s = 60, write_timeout_s = 60;
  int max_connections = 256;  // open connections (503 and close beyond); also the listen backlog
  int max_per_address = 32;   // open connections from one client address
  std::vector<std::string> allowed_hosts;  // Host names accepted besides IP literals and localhost
  // A character with a rig (character::Character of the server's face): format=arkit answers its
  // weights, for /v1/animate and streams. null = none (format=arkit is a 400).
  std::shared_ptr<const character::Character> character;
  std::string model_name;     // what /v1/models (and the viewer) call the model ("" = its dataset)
  std::string temp_dir;       // uploads are decoded from files here ("" = $TMPDIR or /tmp)
  // The bundled templates' default landmark sets (models/landmarks, retarget::default_landmarks):
  // the /retarget page starts its rows with the face's set, if it is one of them ("" = none).
  std::string landmarks_dir;
  // One JSON object per request (method, path, status, ms, bytes, ...); null = none.
  std::function<void(const std::string&)> log;
};

class AnimationServer {
 public:
  // `face`: the neutral face animated when a request brings none; its triangles (if any)
  // are what glb and mp4 draw. Throws codetalker::Error for a face of the wrong size.
  AnimationServer(Animator model, Face face, AnimationServerOptions options = {});
  ~AnimationServer();  // stops (in-flight requests finish) and joins
  AnimationServer(const AnimationServer&) = delete;
  AnimationServer& operator=(const AnimationServer&) = delete;

  int bind();    // Error when the address is taken; returns the port
  void run();    // serves until stop(); binds first if needed
  int start();   // bind() + run() on a background thread; returns the port
  void stop();   // no new connections; requests in flight finish
  int port() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace codetalker::serve
