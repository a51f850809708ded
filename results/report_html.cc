// The report as HTML (results/report.h): tables, stacked bars of the outcomes and loss curves
// as inline SVG, and the page's CSS.
#include <algorithm>
#include <cstdio>
#include <functional>
#include <map>
#include <sstream>

#include "results/report.h"
#include "results/report_tables.h"

namespace vabs::results {
namespace {

std::string HtmlEscape(const std::string& s) {
  return Escape(s, "<>&\"", {"&lt;", "&gt;", "&amp;", "&quot;"});
}

// --- SVG charts ---------------------------------------------------------------------------

const char* kSuccessColour = "#2e7d32";
const char* kCollisionColour = "#c62828";
const char* kTimeoutColour = "#8d6e63";

// Stacked bars of one (town, weather split): one group per variant, one bar per density.
std::string StackedBarsSvg(const std::vector<Bar>& bars, const std::string& title) {
  const int bar_w = 22, gap = 4, group_gap = 18, height = 160, top = 24, left = 34;
  std::vector<std::string> variants;
  for (const auto& b : bars) {
    if (std::find(variants.begin(), variants.end(), b.variant) == variants.end()) {
      variants.push_back(b.variant);
    }
  }
  int x = left;
  std::ostringstream body;
  for (const auto& v : variants) {
    const int group_x = x;
    for (const auto& b : bars) {
      if (b.variant != v) continue;
      double y = top + height;
      const std::pair<double, const char*> parts[] = {{b.success, kSuccessColour},
                                                      {b.collision, kCollisionColour},
                                                      {b.timeout, kTimeoutColour}};
      const char* names[] = {"success", "collision", "timeout"};
      for (int i = 0; i < 3; ++i) {
        const double h = std::clamp(parts[i].first, 0.0, 100.0) / 100.0 * height;
        y -= h;
        char rect[256];
        std::snprintf(rect, sizeof rect,
                      "<rect class=\"bar-%s\" x=\"%d\" y=\"%.1f\" width=\"%d\" height=\"%.1f\" "
                      "fill=\"%s\"><title>%s %s %s: %.1f%%</title></rect>",
                      names[i], x, y, bar_w, h, parts[i].second, HtmlEscape(v).c_str(),
                      DensityLetter(b.density).c_str(), names[i], parts[i].first);
        body << rect;
      }
      body << "<text x=\"" << x + bar_w / 2 << "\" y=\"" << top + height + 12
           << "\" font-size=\"10\" text-anchor=\"middle\">" << DensityLetter(b.density)
           << "</text>";
      x += bar_w + gap;
    }
    body << "<text x=\"" << (group_x + x - gap) / 2 << "\" y=\"" << top + height + 26
         << "\" font-size=\"11\" text-anchor=\"middle\">" << HtmlEscape(v) << "</text>";
    x += group_gap;
  }
  const int width = std::max(x + 10, 240);
  std::ostringstream svg;
  svg << "<svg class=\"stacked-bars\" xmlns=\"http://www.w3.org/2000/svg\" width=\"" << width
      << "\" height=\"" << top + height + 34 << "\" role=\"img\">";
  svg << "<text x=\"" << left << "\" y=\"14\" font-size=\"12\">" << HtmlEscape(title) << "</text>";
  for (int pct = 0; pct <= 100; pct += 50) {
    const double y = top + height - pct / 100.0 * height;
    svg << "<line x1=\"" << left - 4 << "\" x2=\"" << width - 6 << "\" y1=\"" << y << "\" y2=\""
        << y << "\" stroke=\"#ddd\"/><text x=\"" << left - 6 << "\" y=\"" << y + 3
        << "\" font-size=\"9\" text-anchor=\"end\">" << pct << "</text>";
  }
  svg << body.str() << "</svg>";
  return svg.str();
}

// Loss curves of one kind in one chart: one polyline per curve, named by `name_of` (its seed,
// or its variant).
std::string LossCurvesSvg(const std::vector<const Curve*>& curves, const std::string& title,
                          const std::function<std::string(const Curve&)>& name_of) {
  const int width = 360, height = 160, left = 44, top = 22, right = 10, bottom = 22;
  int64_t max_step = 1;
  double lo = 1e300, hi = -1e300;
  for (const auto* c : curves) {
    for (const auto& [step, loss] : c->points) {
      max_step = std::max(max_step, step);
      lo = std::min(lo, loss);
      hi = std::max(hi, loss);
    }
  }
  if (hi <= lo) hi = lo + 1;
  const char* palette[] = {"#1565c0", "#ef6c00", "#6a1b9a", "#00838f", "#ad1457", "#558b2f"};
  std::ostringstream svg;
  svg << "<svg class=\"loss-curves\" xmlns=\"http://www.w3.org/2000/svg\" width=\"" << width
      << "\" height=\"" << height << "\" role=\"img\"><text x=\"" << left
      << "\" y=\"14\" font-size=\"12\">" << HtmlEscape(title) << "</text>";
  char label[64];
  std::snprintf(label, sizeof label, "%.3g", hi);
  svg << "<text x=\"" << left - 4 << "\" y=\"" << top + 4
      << "\" font-size=\"9\" text-anchor=\"end\">" << label << "</text>";
  std::snprintf(label, sizeof label, "%.3g", lo);
  svg << "<text x=\"" << left - 4 << "\" y=\"" << height - bottom
      << "\" font-size=\"9\" text-anchor=\"end\">" << label << "</text>";
  svg << "<text x=\"" << width - right << "\" y=\"" << height - 6
      << "\" font-size=\"9\" text-anchor=\"end\">step " << max_step << "</text>";
  int i = 0;
  for (const auto* c : curves) {
    svg << "<polyline fill=\"none\" stroke-width=\"1.5\" stroke=\"" << palette[i++ % 6]
        << "\" points=\"";
    for (const auto& [step, loss] : c->points) {
      const double x = left + (width - left - right) * static_cast<double>(step) / max_step;
      const double y = top + (height - top - bottom) * (hi - loss) / (hi - lo);
      std::snprintf(label, sizeof label, "%.1f,%.1f ", x, y);
      svg << label;
    }
    svg << "\"><title>" << HtmlEscape(name_of(*c)) << "</title></polyline>";
  }
  svg << "</svg>";
  return svg.str();
}

constexpr const char* kPageCss = R"css(
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
table.vabs { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 13px; }
table.vabs th, table.vabs td { border: 1px solid #ccc; padding: 2px 8px; }
table.vabs td.num { text-align: right; font-variant-numeric: tabular-nums; }
table.vabs th { background: #f3f3f3; }
p.note { font-size: 12px; color: #555; margin-top: -1em; }
.charts { display: flex; flex-wrap: wrap; gap: 1em; }
.legend span { display: inline-block; width: 10px; height: 10px; margin: 0 4px 0 12px; }
)css";

}  // namespace

const char* ReportCss() { return kPageCss; }

std::string RenderHtmlFragment(const Report& report) {
  std::ostringstream out;
  for (const auto& t : report.tables) {
    out << "<h2>" << HtmlEscape(t.title) << "</h2>\n<table class=\"vabs\" data-table=\"" << t.id
        << "\"><thead><tr>";
    for (const auto& h : t.headers) out << "<th>" << HtmlEscape(h) << "</th>";
    out << "</tr></thead><tbody>";
    for (const auto& row : t.rows) {
      out << "<tr>";
      for (const auto& cell : row) {
        out << (LooksNumeric(cell) ? "<td class=\"num\">" : "<td>") << HtmlEscape(cell) << "</td>";
      }
      out << "</tr>";
    }
    if (t.rows.empty()) {
      out << "<tr><td colspan=\"" << t.headers.size() << "\">no rows yet</td></tr>";
    }
    out << "</tbody></table>\n";
    if (!t.note.empty()) out << "<p class=\"note\">" << HtmlEscape(t.note) << "</p>\n";
  }
  // Stacked bars: one chart per (town, weather split).
  out << "<h2>Success / collision / timeout</h2>\n<div class=\"legend\"><span style=\"background:"
      << kSuccessColour << "\"></span>success<span style=\"background:" << kCollisionColour
      << "\"></span>collision<span style=\"background:" << kTimeoutColour
      << "\"></span>timeout</div>\n<div class=\"charts\" id=\"bars\">";
  std::map<std::pair<std::string, std::string>, std::vector<Bar>> groups;
  for (const auto& b : report.bars) groups[{b.town, b.weather_split}].push_back(b);
  for (const auto& [key, bars] : groups) {
    out << StackedBarsSvg(bars, key.first + ", " + SplitLabel(key.second));
  }
  if (groups.empty()) out << "<p>no episodes yet</p>";
  out << "</div>\n<h2>Training loss</h2>\n<div class=\"charts\" id=\"curves\">";
  // One chart per kind of curve: a perception net's loss (another net, another scale) would
  // flatten the policies' curves beside it.
  std::map<std::string, std::vector<const Curve*>> policy_by_variant;
  std::vector<const Curve*> perception;
  for (const auto& c : report.curves) {
    if (c.stage == "train_perception") {
      perception.push_back(&c);
    } else {
      policy_by_variant[c.variant].push_back(&c);
    }
  }
  for (const auto& [variant, curves] : policy_by_variant) {
    out << LossCurvesSvg(curves, variant + ": policy loss per seed", [](const Curve& c) {
      return "seed " + std::to_string(c.training_seed);
    });
  }
  if (!perception.empty()) {
    out << LossCurvesSvg(perception, "perception loss per variant",
                         [](const Curve& c) { return c.variant; });
  }
  if (report.curves.empty()) out << "<p>no training curves yet</p>";
  out << "</div>\n";
  return out.str();
}

std::string RenderHtmlPage(const Report& report) {
  std::ostringstream out;
  out << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>vabs: "
      << HtmlEscape(report.study) << "</title><style>" << kPageCss << "</style></head><body>\n"
      << "<h1>Study " << HtmlEscape(report.study) << "</h1>\n"
      << RenderHtmlFragment(report) << "</body></html>\n";
  return out.str();
}

}  // namespace vabs::results
