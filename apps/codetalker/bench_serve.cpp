#include "bench_serve.h"

#include <unistd.h>

#include <filesystem>
#include <iostream>
#include <sstream>

#include "codetalker/data/synth.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/serve/load_test.h"

namespace codetalker::cli {

void ServeBenchArgs::add_to(CLI::App& sub) {
  sub.add_flag("--serve", enabled,
               "Instead: load-test `codetalker serve` (a child process on a loopback port, the bundled model "
               "unless --serve-args say otherwise) at 1, 4 and 16 concurrent clients, 4 beside 30 slowloris and 200 "
               "idle connections, then its RSS over "
               "--serve-rss requests");
  sub.add_option("--serve-wav", wav, "--serve: the clip each request sends (default: a 2.8 s eSpeak sentence)");
  sub.add_option("--serve-query", query, "--serve: path and query of each request")->capture_default_str();
  sub.add_option("--serve-args", server_args, "--serve: extra `codetalker serve` flags, space-separated (e.g. \"--workers 2\")");
  sub.add_option("--serve-requests", requests, "--serve: requests per concurrency level")->capture_default_str()
      ->check(CLI::Range(1, 100000));
  sub.add_option("--serve-rss", rss_requests, "--serve: requests of the RSS check (0 = none)")->capture_default_str()
      ->check(CLI::Range(0, 1000000));
}

int ServeBenchArgs::run(bool quiet) const {
  serve::LoadTestOptions o;
  char exe[4096];
  const ssize_t n = ::readlink("/proc/self/exe", exe, sizeof exe - 1);
  if (n <= 0) throw Error("bench --serve: cannot find the codetalker executable (/proc/self/exe)");
  o.server_exe.assign(exe, static_cast<size_t>(n));
  std::istringstream args(server_args);
  for (std::string a; args >> a;) o.server_args.push_back(a);
  o.query = query;
  o.requests_per_level = requests;
  o.rss_requests = rss_requests;
  o.quiet = quiet;
  o.audio_path = wav;
  std::string tmp;
  if (o.audio_path.empty()) {
    data::synth::Voice v;
    v.name = "en+m3";
    tmp = (std::filesystem::temp_directory_path() / ("codetalker-bench-serve-" + std::to_string(::getpid()) + ".wav")).string();
    io::write_wav(tmp, data::synth::synthesize("Speech driven facial animation with a discrete prior.", v).samples, 16000);
    o.audio_path = tmp;
  }
  std::cout << "bench --serve: POST " << o.query << " with " << o.audio_path << " ("
            << io::audio_info(o.audio_path).frames / 16000.0 << " s), server flags: '" << server_args << "'" << std::endl;
  serve::LoadTestResult r;
  try {
    r = serve::run_load_test(o);
  } catch (...) {
    if (!tmp.empty()) std::filesystem::remove(tmp);
    throw;
  }
  if (!tmp.empty()) std::filesystem::remove(tmp);
  std::cout << serve::format_load_test(r);
  return r.server_exit == 0 ? 0 : 1;
}

}  // namespace codetalker::cli
