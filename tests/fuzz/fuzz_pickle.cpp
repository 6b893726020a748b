// libFuzzer target: the safe pickle VM (plus the checkpoint allow-list shape).
#include <cstddef>
#include <cstdint>

#include "codetalker/io/error.h"
#include "codetalker/io/pickle.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace pk = codetalker::io::pickle;
  pk::LoadOptions o;
  o.allowed_globals = {"argparse.Namespace", "torch._utils._rebuild_tensor_v2"};
  o.persistent_load = [](const pk::ValuePtr& pid) { return pid; };
  try {
    pk::ValuePtr v = pk::loads(data, size, "fuzz", o);
    // Exercise the helpers and the writer on whatever came out.
    (void)v->describe();
    if (v->kind == pk::Kind::Dict) (void)v->get("a");
    try {
      (void)pk::dumps(*v);
    } catch (const codetalker::Error&) {
    }
  } catch (const codetalker::Error&) {
  }
  return 0;
}
