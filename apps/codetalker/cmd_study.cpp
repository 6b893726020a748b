// codetalker study make|serve|report: the user study (supplement Fig. 3; docs/STUDY.md).
#include <iostream>
#include <memory>
#include <sstream>

#include "codetalker/io/error.h"
#include "codetalker/serve/report.h"
#include "codetalker/serve/server.h"
#include "codetalker/serve/store.h"
#include "codetalker/serve/study.h"
#include "command.h"
#include "serve_until_signal.h"

namespace codetalker::cli {

namespace {

struct StudyArgs {
  serve::MakeStudyOptions make;
  std::string names, questions;
  std::string study, db = "study.sqlite", out;
  serve::ServerOptions server;
  double min_duration = 120;
  bool access_log = false;
};

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::stringstream in(s);
  std::string item;
  while (std::getline(in, item, sep)) out.push_back(item);
  return out;
}

int run_make(StudyArgs& a, bool quiet) {
  const auto names = split(a.names, ',');
  if (names.size() != 2) throw Error("study make: --names takes two method names A,B, got '" + a.names + "'");
  a.make.name_a = names[0];
  a.make.name_b = names[1];
  if (!a.questions.empty()) a.make.questions = split(a.questions, '|');
  a.make.quiet = quiet;
  const serve::Study s = serve::make_study(a.make);
  if (!quiet)
    std::cerr << "study make: " << s.pairs.size() << " pairs (" << 2 * s.pairs.size() << " videos) -> "
              << a.make.out << "/study.yaml\n";
  return 0;
}

int run_serve(StudyArgs& a, bool quiet) {
  if (a.study.empty()) throw Error("study serve needs --study STUDY/study.yaml");
  const serve::Study s = serve::load_study(a.study);
  if (a.access_log && !quiet) a.server.log = [](const std::string& line) { std::cerr << line << "\n"; };
  serve::StudyServer server(s, a.db, a.server);
  const int port = server.bind();
  // The first stdout line: what scripts (and the browser test) read for the port.
  std::cout << "listening on http://" << a.server.host << ":" << port << "/" << std::endl;
  if (!quiet)
    std::cerr << "study serve: " << s.pairs.size() << " pairs, " << s.questions.size() << " questions, database "
              << a.db << " (Ctrl-C to stop)\n";
  serve_until_signal(server);
  return 0;
}

int run_report(StudyArgs& a, bool quiet) {
  if (a.study.empty()) throw Error("study report needs --study STUDY/study.yaml");
  if (a.out.empty()) throw Error("study report needs --out REPORT folder");
  const serve::Study s = serve::load_study(a.study);
  serve::StudyStore::Options o;
  o.read_only = true;
  serve::StudyStore store(s, a.db, o);
  const serve::StudyReport r = serve::analyse_study(s, store.data(), a.min_duration);
  serve::write_study_report(a.out, r);
  if (!quiet) std::cout << serve::format_report_markdown(r);
  return 0;
}

}  // namespace

Command study_command() {
  return {"study", "User study: render A/B video pairs, serve the web page, report preferences",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto a = std::make_shared<StudyArgs>();
            auto action = std::make_shared<std::function<int()>>();
            sub.require_subcommand(1);
            sub.fallthrough();  // -q after make/serve/report reaches the study command
            CLI::App* make = sub.add_subcommand("make", "Render video pairs of two methods and write study.yaml");
            make->add_option("--a", a->make.a_dir, "Predictions of method A (<clip>.npy)")->required();
            make->add_option("--b", a->make.b_dir, "Predictions of method B (same file names)")->required();
            make->add_option("--names", a->names, "Method names A,B (e.g. CodeTalker,FaceFormer)")->required();
            make->add_option("--mesh", a->make.mesh, "Template mesh whose faces are drawn")
                ->required()->check(CLI::ExistingFile);
            make->add_option("--wav-dir", a->make.wav_dir, "Speech: <clip>.wav (or <stem>.wav for <stem>_condition_*.npy)")
                ->required();
            make->add_option("--dataset", a->make.dataset, "vocaset or BIWI: camera and fps (default: from the vertex count)");
            make->add_option("--clips", a->make.clips, "Use the first N common clips (default: all)")->check(CLI::Range(0, 100000));
            make->add_option("--size", a->make.size, "Video size in pixels (square, even)")->capture_default_str();
            make->add_option("--max-plays", a->make.max_plays, "Plays allowed per video")->capture_default_str()
                ->check(CLI::Range(1, 100));
            make->add_option("--title", a->make.title, "Study title");
            make->add_option("--instructions", a->make.instructions, "Instructions shown first");
            make->add_option("--questions", a->questions, "Questions separated by | (default: the paper's two)");
            make->add_option("--out", a->make.out, "Study folder (study.yaml + videos/)")->required();
            make->callback([a, action, &g] { *action = [a, &g] { return run_make(*a, g.quiet); }; });

            CLI::App* srv = sub.add_subcommand("serve", "Serve the study page and API (SQLite database)");
            srv->add_option("--study", a->study, "study.yaml")->required()->check(CLI::ExistingFile);
            srv->add_option("--host", a->server.host, "Address to bind (0.0.0.0 for every interface)")->capture_default_str();
            srv->add_option("--port", a->server.port, "Port (0 = any free one, printed)")->capture_default_str()
                ->check(CLI::Range(0, 65535));
            srv->add_option("--db", a->db, "SQLite database (created if missing)")->capture_default_str();
            srv->add_option("--workers", a->server.threads, "Request worker threads")->capture_default_str()->check(CLI::Range(1, 256));
            srv->add_option("--max-participants", a->server.max_participants, "Refuse new participants beyond this")
                ->capture_default_str()->check(CLI::Range(int64_t(1), int64_t(100000000)));
            srv->add_option("--max-connections", a->server.max_connections,
                            "Open connections in all (also the listen backlog); beyond: 503")
                ->capture_default_str()->check(CLI::Range(1, 65536));
            srv->add_option("--max-per-address", a->server.max_per_address, "Open connections from one client address")
                ->capture_default_str()->check(CLI::Range(1, 65536));
            srv->add_option("--allow-host", a->server.allowed_hosts,
                            "A Host name to accept besides IP addresses and localhost (repeatable; behind a proxy or DNS name)");
            srv->add_flag("--log", a->access_log, "Print one line per request on stderr (tokens are not logged)");
            srv->callback([a, action, &g] { *action = [a, &g] { return run_serve(*a, g.quiet); }; });

            CLI::App* rep = sub.add_subcommand("report", "Preference table, Wilson CIs, binomial tests, chart");
            rep->add_option("--db", a->db, "SQLite database of `study serve`")->required()->check(CLI::ExistingFile);
            rep->add_option("--study", a->study, "study.yaml")->required()->check(CLI::ExistingFile);
            rep->add_option("--min-duration", a->min_duration,
                            "Discard participants who finished faster (seconds; the paper: 120)")
                ->capture_default_str()->check(CLI::Range(0.0, 1e9));
            rep->add_option("--out", a->out, "Report folder (study.md, .csv, .json, .png, .svg)")->required();
            rep->callback([a, action, &g] { *action = [a, &g] { return run_report(*a, g.quiet); }; });
            return [action]() { return (*action)(); };
          }};
}

}  // namespace codetalker::cli
