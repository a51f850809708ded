// The report as text (results/report.h): Markdown, LaTeX, CSV and JSON lines; and the escapes
// and cell tests the renderers share (results/report_tables.h).
#include <algorithm>
#include <cctype>
#include <sstream>

#include "results/report.h"
#include "results/report_tables.h"

namespace vabs::results {

using nlohmann::json;

std::string Escape(const std::string& s, const std::string& specials,
                   const std::vector<std::string>& replacements) {
  std::string out;
  for (char ch : s) {
    const auto pos = specials.find(ch);
    if (pos == std::string::npos) {
      out += ch;
    } else {
      out += replacements[pos];
    }
  }
  return out;
}

bool LooksNumeric(const std::string& s) {
  return !s.empty() && (std::isdigit(static_cast<unsigned char>(s[0])) || s.rfind("±", 0) == 0);
}

namespace {

std::string LatexEscape(const std::string& s) {
  std::string out = Escape(s, "_%&#$", {"\\_", "\\%", "\\&", "\\#", "\\$"});
  size_t pos;
  while ((pos = out.find("±")) != std::string::npos) out.replace(pos, 2, "$\\pm$");
  return out;
}

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  return "\"" + Escape(s, "\"", {"\"\""}) + "\"";
}

// Display width of UTF-8 text: its code points (the report's text has no wide characters).
size_t Utf8Width(const std::string& s) {
  size_t n = 0;
  for (unsigned char ch : s) n += (ch & 0xC0) != 0x80;
  return n;
}

}  // namespace

std::string RenderMarkdown(const Report& report) {
  std::ostringstream out;
  out << "# Study " << (report.study.empty() ? "(unnamed)" : report.study) << "\n";
  for (const auto& t : report.tables) {
    out << "\n## " << t.title << "\n\n";
    std::vector<size_t> width(t.headers.size(), 3);
    for (size_t c = 0; c < t.headers.size(); ++c) {
      width[c] = std::max(width[c], Utf8Width(t.headers[c]));
    }
    for (const auto& row : t.rows) {
      for (size_t c = 0; c < row.size() && c < width.size(); ++c) {
        width[c] = std::max(width[c], Utf8Width(row[c]));
      }
    }
    auto line = [&](const std::vector<std::string>& cells, bool header) {
      out << "|";
      for (size_t c = 0; c < width.size(); ++c) {
        const std::string cell = c < cells.size() ? cells[c] : "";
        const std::string pad(width[c] - Utf8Width(cell), ' ');
        // Numbers right-aligned, text left-aligned.
        out << " " << (!header && LooksNumeric(cell) ? pad + cell : cell + pad) << " |";
      }
      out << "\n";
    };
    line(t.headers, true);
    out << "|";
    for (size_t c = 0; c < width.size(); ++c) out << std::string(width[c] + 2, '-') << "|";
    out << "\n";
    for (const auto& row : t.rows) line(row, false);
    if (t.rows.empty()) out << "\n(no rows yet)\n";
    if (!t.note.empty()) out << "\n" << t.note << "\n";
  }
  return out.str();
}

std::string RenderLatex(const Report& report) {
  std::ostringstream out;
  out << "% vabs report: study " << report.study << "\n";
  for (const auto& t : report.tables) {
    out << "\n\\begin{table}[t]\n\\centering\n\\caption{" << LatexEscape(t.title) << "}\n";
    out << "\\begin{tabular}{l" << std::string(t.headers.size() - 1, 'c') << "}\n";
    for (size_t c = 0; c < t.headers.size(); ++c) {
      out << (c ? " & " : "") << "\\textbf{" << LatexEscape(t.headers[c]) << "}";
    }
    out << " \\\\\n\\hline\n";
    for (const auto& row : t.rows) {
      for (size_t c = 0; c < row.size(); ++c) out << (c ? " & " : "") << LatexEscape(row[c]);
      out << " \\\\\n";
    }
    out << "\\end{tabular}\n\\end{table}\n";
  }
  return out.str();
}

std::string RenderCsv(const Report& report) {
  std::ostringstream out;
  for (const auto& t : report.tables) {
    out << "# " << t.title << "\n";
    out << CsvField("table");
    for (const auto& h : t.headers) out << "," << CsvField(h);
    out << "\n";
    for (const auto& row : t.rows) {
      out << t.id;
      for (const auto& cell : row) out << "," << CsvField(cell);
      out << "\n";
    }
    out << "\n";
  }
  return out.str();
}

std::string RenderJsonLines(const Report& report) {
  std::ostringstream out;
  for (const auto& t : report.tables) {
    for (const auto& r : t.records) {
      json line = {{"table", t.id}};
      line.update(r);
      out << line.dump() << "\n";
    }
  }
  return out.str();
}

}  // namespace vabs::results
