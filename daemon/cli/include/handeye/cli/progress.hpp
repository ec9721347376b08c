// The progress display of `handeyectl calibrate` on a terminal: one line, redrawn in place with a
// carriage return, that shows the views taken of those planned, a bar, the live standard
// deviations (translation in mm, rotation in deg, the largest over the three axes) and the time
// left. Events that say something new (the plan, a retried or skipped view, the solve, the return
// to the start pose) scroll above it as the lines `describe_line` makes; the final line is printed
// as it is without a terminal.
//
// Three parts: CalibrationProgress folds the daemon's lines into what the bar shows (no clock, no
// terminal: the caller passes the time); render_progress_bar turns that into text for a width;
// TerminalProgress writes both to a stream. Off a terminal, or with --json, none of this is used.
#pragma once

#include <functional>
#include <iosfwd>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

namespace handeye::cli {

/// What one response line is to the display.
enum class ProgressLine {
  kBar,     ///< a view taken: only the bar changes
  kNotice,  ///< printed as a line of its own above the bar
  kFinal,   ///< the request's final line (or one that is not a progress event): printed, bar gone
};

/// The state of one calibration as its progress events tell it.
class CalibrationProgress {
 public:
  /// Folds one line the daemon sent in; now_s is its arrival time on any monotonic clock (seconds).
  /// A view counts as taken once, when its first "view" or "estimate" event comes ("retry" does
  /// not count it: the view is taken again later; "skipped" counts it, it will not come back).
  ProgressLine add(const std::string& line, double now_s);

  /// True between the plan and the solve: the bar is on screen.
  [[nodiscard]] bool bar_active() const { return bar_active_; }
  [[nodiscard]] int views_taken() const { return static_cast<int>(taken_.size()); }
  [[nodiscard]] int views_planned() const { return views_planned_; }
  /// The largest of the three live standard deviations, once the daemon has a live estimate.
  [[nodiscard]] const std::optional<double>& stddev_translation_m() const { return stddev_translation_m_; }
  [[nodiscard]] const std::optional<double>& stddev_rotation_deg() const { return stddev_rotation_deg_; }
  /// The mean time per view so far (first taken view to last) times the views still to take;
  /// nothing before two views are taken.
  [[nodiscard]] std::optional<double> seconds_left() const;

 private:
  int views_planned_ = 0;
  bool bar_active_ = false;
  std::set<int> taken_;               // 1-based view indices
  std::vector<double> taken_at_s_;    // arrival time of each view counted, in order
  std::optional<double> stddev_translation_m_;
  std::optional<double> stddev_rotation_deg_;
};

/// The bar as text of at most width_columns - 1 characters (nothing is written in the last column,
/// so the line never wraps), e.g.
///   "view  7/18 [########...........] t +-0.042 mm  r +-0.0051 deg  0:42 left"
/// "--" stands for a value not known yet. On a narrow terminal the bar shrinks, then goes, then the
/// time left, then the rotation; what still does not fit is cut.
std::string render_progress_bar(const CalibrationProgress& progress, int width_columns);

/// "m:ss" (or "h:mm:ss" from an hour on) of a non-negative duration, rounded to the second.
std::string format_duration(double seconds);

/// Writes a calibration's lines to a terminal: notices and the final line as lines, the bar
/// redrawn in place after each. `width` gives the terminal's columns at the time of drawing,
/// `now_s` a monotonic clock in seconds.
class TerminalProgress {
 public:
  TerminalProgress(std::ostream& out, std::function<int()> width, std::function<double()> now_s);
  ~TerminalProgress();  ///< ends the bar's line if one is on screen
  TerminalProgress(const TerminalProgress&) = delete;
  TerminalProgress& operator=(const TerminalProgress&) = delete;

  void on_line(const std::string& line);
  /// Ends the bar's line (if drawn) so that what comes next starts on a line of its own.
  void break_line();
  /// A stream that breaks the bar's line before anything written to it, then writes to `err`
  /// (the client's messages land on a line of their own, not after the bar).
  std::ostream& messages(std::ostream& err);

 private:
  void draw();
  void erase();

  std::ostream& out_;
  std::function<int()> width_;
  std::function<double()> now_s_;
  CalibrationProgress progress_;
  int drawn_columns_ = 0;  // > 0 while the bar is on screen without its line ended
  class BreakingBuf;
  std::unique_ptr<BreakingBuf> messages_buf_;
  std::unique_ptr<std::ostream> messages_;
};

/// The columns of the terminal on fd (TIOCGWINSZ), else $COLUMNS, else 80.
int terminal_columns(int fd);

}  // namespace handeye::cli
