// codetalker: speech-driven 3D facial animation (CodeTalker, CVPR 2023).
#include <iostream>

#include "codetalker/io/error.h"
#include "codetalker/runtime.h"
#include "command.h"

int main(int argc, char** argv) {
  using namespace codetalker::cli;
  CLI::App app{"codetalker: speech-driven 3D facial animation with a discrete motion prior (CodeTalker)"};
  app.set_version_flag("--version", std::string("codetalker ") + CODETALKER_VERSION);
  app.require_subcommand(1);
  GlobalOptions globals;
  app.add_flag("-q,--quiet", globals.quiet, "No progress output");
  app.add_option("--threads", globals.threads, "BLAS threads (default: one per core)");

  std::function<int()> action;
  for (const Command& c : commands()) {
    CLI::App* sub = app.add_subcommand(c.name, c.summary);
    sub->add_flag("-q,--quiet", globals.quiet, "No progress output");  // also accepted after the subcommand
    auto run = std::make_shared<std::function<int()>>();
    *run = c.setup(*sub, globals);
    sub->callback([run, &action] { action = *run; });
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help/--version exit 0; every bad command line exits 1, like every other bad input.
    return app.exit(e) == 0 ? 0 : 1;
  }
  try {
    codetalker::configure_runtime(globals.threads);
    return action ? action() : 0;
  } catch (const codetalker::Error& e) {
    std::cerr << "codetalker: error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "codetalker: error: " << e.what() << "\n";
    return 1;
  }
}
