// What every C API entry point shares (src/capi/*.cpp): the thread-local message of
// ct_last_error, `guarded` (every exception becomes a status and that message), argument
// checks and buffers handed to the caller.
#pragma once

#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <new>
#include <string>
#include <vector>

#include "codetalker/codetalker.h"
#include "codetalker/codetalker_c.h"

namespace codetalker::capi {

inline thread_local std::string t_error;

inline ct_status fail(ct_status status, const char* message) noexcept {
  try {
    t_error = message;
  } catch (...) {
    // No memory for the message: keep the status, say what little we can.
    t_error.clear();
  }
  return status;
}

// A failure the C layer itself detects, with its own status.
struct CError {
  ct_status status;
  std::string message;
};

[[noreturn]] inline void throw_status(ct_status status, std::string message) { throw CError{status, std::move(message)}; }

inline void need(const void* p, const char* fn, const char* what) {
  if (!p) throw_status(CT_ERROR_INVALID_ARGUMENT, std::string(fn) + ": " + what + " is NULL");
}

// Runs f; every exception becomes a status and ct_last_error's message. `error_status`
// is what a plain codetalker::Error means for this call (files → FORMAT, values → INVALID).
template <class F>
ct_status guarded(ct_status error_status, F&& f) noexcept {
  try {
    f();
    return CT_OK;
  } catch (const CError& e) {
    return fail(e.status, e.message.c_str());
  } catch (const codetalker::Cancelled& e) {
    return fail(CT_CANCELLED, e.what());
  } catch (const codetalker::FormatError& e) {
    // The file at fault cannot be opened at all, or it is there and malformed.
    const bool unreadable = !e.path().empty() && ::access(e.path().c_str(), R_OK) != 0;
    return fail(unreadable ? CT_ERROR_FILE : CT_ERROR_FORMAT, e.what());
  } catch (const codetalker::Error& e) {
    return fail(error_status, e.what());
  } catch (const std::bad_alloc&) {
    return fail(CT_ERROR_OUT_OF_MEMORY, "out of memory");
  } catch (const std::exception& e) {
    return fail(CT_ERROR_INTERNAL, e.what());
  } catch (...) {
    return fail(CT_ERROR_INTERNAL, "unknown exception");
  }
}

inline std::string str(const char* s) { return s ? s : ""; }

// A malloc'ed copy (released with ct_free / free); NULL for an empty vector.
template <class T>
T* malloc_copy(const std::vector<T>& v) {
  if (v.empty()) return nullptr;
  T* p = static_cast<T*>(std::malloc(v.size() * sizeof(T)));
  if (!p) throw std::bad_alloc();
  std::memcpy(p, v.data(), v.size() * sizeof(T));
  return p;
}

// A ct_face of malloc'ed copies of `vertices` and `triangles` (released with ct_face_free).
inline ct_face face_of(const std::vector<float>& vertices, const std::vector<int32_t>& triangles) {
  ct_face out{};
  out.vertices = malloc_copy(vertices);
  try {
    out.triangles = malloc_copy(triangles);
  } catch (...) {
    std::free(out.vertices);
    throw;
  }
  out.vertices_len = vertices.size();
  out.triangles_len = triangles.size();
  return out;
}

// Accessors without a status: 0 / NULL and the message for a NULL handle.
template <class H>
bool have(const H* h, const char* fn) noexcept {
  if (h) return true;
  try {
    t_error = std::string(fn) + ": NULL handle";
  } catch (...) {
    t_error.clear();
  }
  return false;
}

}  // namespace codetalker::capi
