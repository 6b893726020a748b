// Shared helpers of the dataset preparation (not installed).
#pragma once

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/data/prepare.h"
#include "codetalker/io/array.h"

namespace codetalker::data::detail {


bool is_file(const std::string& path);
bool is_dir(const std::string& path);
void make_dirs(const std::string& path);  // mkdir -p; FormatError on failure
std::vector<std::string> list_dir(const std::string& path);  // sorted names, no . / ..
// Whether `path` is a readable .npy whose shape is `shape` (a finished output).
bool npy_has_shape(const std::string& path, const std::vector<int64_t>& shape);
// Whether `path` exists with exactly `size` bytes.
bool file_has_size(const std::string& path, uint64_t size);

void add_issue(PrepareReport& r, PrepareIssue::Severity s, const std::string& seq,
               const std::string& path, const std::string& what);

// Why `name` (a subject or sentence name read from a data file) cannot become part of an
// output file name: "" when it is [A-Za-z0-9_.-]+ without a leading dot, else the reason.
std::string unsafe_name_reason(const std::string& name);

// Sorted list of frame numbers -> description of the gaps ("" when none).
std::string describe_gaps(const std::vector<int64_t>& sorted_frames);

}  // namespace codetalker::data::detail
