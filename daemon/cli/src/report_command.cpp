// handeyectl report: finds the result and its session, renders the page, writes it atomically.
#include <fstream>
#include <ostream>
#include <sstream>

#include "handeye/cli/commands.hpp"
#include "handeye/io/files.hpp"

#ifdef HANDEYE_HAVE_VISION
#include "handeye/report/report.hpp"
#endif

namespace handeye::cli {

namespace fs = std::filesystem;

#ifdef HANDEYE_HAVE_VISION
namespace {

bool same_bytes(const fs::path& a, const std::string& text) {
  std::error_code ec;
  if (fs::file_size(a, ec) != text.size() || ec) return false;
  try {
    return io::read_file(a) == text;
  } catch (const std::exception&) {
    return false;
  }
}

// The session a result was solved from, where the daemon's state directory or `solve -o` puts it:
// session.json beside the result; history/STAMP.json -> sessions/STAMP/; result.json -> the
// sessions/STAMP/ of the history entry with the same bytes.
std::optional<fs::path> find_session(const fs::path& result, const std::string& text) {
  std::error_code ec;
  const fs::path dir = result.parent_path().empty() ? fs::path(".") : result.parent_path();
  if (fs::is_regular_file(dir / "session.json", ec)) return dir / "session.json";
  if (dir.filename() == "history") {
    const fs::path s = dir.parent_path() / "sessions" / result.stem() / "session.json";
    if (fs::is_regular_file(s, ec)) return s;
  }
  for (const auto& e : fs::directory_iterator(dir / "history", ec)) {
    if (e.path().extension() != ".json" || io::is_atomic_write_temporary(e.path()) || !same_bytes(e.path(), text)) continue;
    const fs::path s = dir / "sessions" / e.path().stem() / "session.json";
    if (fs::is_regular_file(s, ec)) return s;
  }
  return std::nullopt;
}

// From the error's kind, as `handeyectl solve` does: a session (or an image it names) that cannot be
// read is 66, one that breaks the format 65.
int input_error_status(const io::InputError& e) {
  return e.kind() == io::InputError::Kind::kUnreadable ? kExitNoInput : kExitDataError;
}

// The result to report and where its session is: a session (solved first unless a result.json
// lies beside it), or a result file whose session is given or looked for. kExitOk or the status.
int read_input(const ReportArgs& args, report::ReportInput& in, std::optional<fs::path>& session_path, std::ostream& err) {
  std::error_code ec;
  const bool is_dir = fs::is_directory(args.input, ec);
  fs::path result_file = args.input;
  if (is_dir || args.input.filename() == "session.json") {
    const fs::path dir = is_dir ? args.input : args.input.parent_path();
    session_path = dir / "session.json";
    result_file = dir / "result.json";
    if (!fs::is_regular_file(result_file, ec)) {  // solved first, as `handeyectl solve DIR` does
      SolveArgs solve;
      solve.session = dir;
      solve.detector = args.detector;
      std::ostringstream text;
      if (const int rc = run_solve(solve, text, err); rc != kExitOk) return rc;
      in.result_name = "solved from " + session_path->string();
      in.result_json = text.str();
      return kExitOk;
    }
  }
  try {
    in.result_json = io::read_file(result_file);
  } catch (const std::exception& e) {
    err << "handeyectl report: " << e.what() << "\n";
    return kExitNoInput;
  }
  in.result_name = result_file.string();
  if (!session_path) session_path = find_session(result_file, in.result_json);
  if (!session_path) {
    err << "handeyectl report: no session found for " << result_file.string()
        << ": the convergence and the per-point residuals are left out (--session DIR gives it)\n";
  }
  return kExitOk;
}

}  // namespace
#endif

int run_report(const ReportArgs& args, std::ostream& out, std::ostream& err) {
#ifdef HANDEYE_HAVE_VISION
  report::ReportInput in;
  in.frames = args.frames;
  in.generator = "handeyectl report";
  std::optional<fs::path> session_path = args.session;
  if (const int rc = read_input(args, in, session_path, err); rc != kExitOk) return rc;
  try {
    if (session_path) in.session = io::load_session(*session_path);
  } catch (const io::InputError& e) {
    err << "handeyectl report: " << e.what() << "\n";
    return input_error_status(e);
  }
  if (args.detector) {
    in.detector = [&](const io::SessionView& v, const io::Session& s, std::string& reason) { return args.detector(*v.image, s, reason); };
  }
  std::string html;
  try {
    html = report::render_report(in);
  } catch (const io::InputError& e) {
    err << "handeyectl report: " << e.what() << "\n";
    return kExitDataError;
  }
  try {
    io::write_file_atomic(args.output, html);
  } catch (const std::exception& e) {
    err << "handeyectl report: " << e.what() << "\n";
    return kExitCantCreate;
  }
  out << "wrote " << args.output.string() << (in.session ? "" : " (without its session)") << "\n";
  return kExitOk;
#else
  (void)args;
  (void)out;
  err << "handeyectl report: this build has no report (it needs the vision library)\n";
  return kExitSoftware;
#endif
}

}  // namespace handeye::cli
