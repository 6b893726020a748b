// The one source of secrets in codetalker: stream ids of `serve`, participant tokens and
// completion codes of `study serve`. Bytes come from the OS CSPRNG (getrandom(2)), never
// from a seeded PRNG whose outputs would let a client predict the next id.
#pragma once

#include <cstddef>
#include <string>

namespace codetalker::serve {

// Fills `buffer` from getrandom(2); throws codetalker::Error when the OS cannot.
void os_random(void* buffer, size_t size);
// `bytes` random bytes as lower-case hex (2 digits a byte). Secrets use at least 16 (128 bits).
std::string random_hex(size_t bytes);

}  // namespace codetalker::serve
