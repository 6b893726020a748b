#include "codetalker/eval/codebook.h"

#include <cmath>
#include <cstdio>
#include <sstream>

#include "codetalker/eval/plot.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"

namespace codetalker::eval {

CodebookUsage codebook_usage(const std::vector<int64_t>& indices, int64_t n_embed) {
  if (n_embed <= 0) throw Error("codebook usage: n_embed must be positive, got " + std::to_string(n_embed));
  if (indices.empty()) throw Error("codebook usage: no code indices");
  CodebookUsage u;
  u.n_embed = n_embed;
  u.counts.assign(static_cast<size_t>(n_embed), 0);
  for (size_t i = 0; i < indices.size(); ++i) {
    int64_t k = indices[i];
    if (k < 0 || k >= n_embed)
      throw Error("codebook usage: index " + std::to_string(k) + " at position " + std::to_string(i) +
                  " is outside [0, " + std::to_string(n_embed) + ")");
    ++u.counts[static_cast<size_t>(k)];
  }
  u.total = static_cast<int64_t>(indices.size());
  u.probs.resize(u.counts.size());
  double h = 0;
  for (size_t k = 0; k < u.counts.size(); ++k) {
    double p = static_cast<double>(u.counts[k]) / static_cast<double>(u.total);
    u.probs[k] = p;
    h += p * std::log(p + 1e-10);
    if (u.counts[k] > 0)
      ++u.used;
    else
      u.dead_codes.push_back(static_cast<int64_t>(k));
  }
  u.perplexity = std::exp(-h);
  return u;
}

void write_csv(const std::string& path, const std::vector<std::string>& header,
               const std::vector<std::vector<std::string>>& rows) {
  io::write_file_atomic(path, [&](std::FILE* f) {
    auto line = [&](const std::vector<std::string>& cells) {
      for (size_t i = 0; i < cells.size(); ++i) {
        const std::string& c = cells[i];
        bool quote = c.find_first_of(",\"\n") != std::string::npos;
        std::string q = c;
        if (quote) {
          q = "\"";
          for (char ch : c) q += ch == '"' ? std::string("\"\"") : std::string(1, ch);
          q += "\"";
        }
        std::fprintf(f, "%s%s", i ? "," : "", q.c_str());
      }
      std::fputc('\n', f);
    };
    line(header);
    for (const auto& r : rows) line(r);
    if (std::ferror(f)) throw Error(path + ": write failed");
  });
}

void write_codebook_usage(const std::string& prefix, const CodebookUsage& u, const std::string& title) {
  std::vector<std::vector<std::string>> rows;
  char buf[64];
  for (size_t k = 0; k < u.counts.size(); ++k) {
    std::snprintf(buf, sizeof buf, "%.9g", u.probs[k]);
    rows.push_back({std::to_string(k), std::to_string(u.counts[k]), buf});
  }
  write_csv(prefix + ".csv", {"code", "count", "fraction"}, rows);
  BarPlot b;
  std::snprintf(buf, sizeof buf, "perplexity %.1f / %lld, %lld used, %lld dead", u.perplexity,
                static_cast<long long>(u.n_embed), static_cast<long long>(u.used),
                static_cast<long long>(u.dead_codes.size()));
  b.title = title.empty() ? std::string("Codebook usage: ") + buf : title + ": " + buf;
  b.xlabel = "code index";
  b.ylabel = "count";
  for (int64_t c : u.counts) b.values.push_back(static_cast<double>(c));
  write_bar_plot(prefix + ".png", b);
  write_bar_plot(prefix + ".svg", b);
}

std::string format_codebook_usage(const CodebookUsage& u) {
  std::ostringstream o;
  char buf[160];
  std::snprintf(buf, sizeof buf, "codes %lld, indices %lld, perplexity %.3f (max %lld), used %lld, dead %lld\n",
                static_cast<long long>(u.n_embed), static_cast<long long>(u.total), u.perplexity,
                static_cast<long long>(u.n_embed), static_cast<long long>(u.used),
                static_cast<long long>(u.dead_codes.size()));
  o << buf;
  return o.str();
}

}  // namespace codetalker::eval
