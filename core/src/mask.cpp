#include "handeye/core/mask.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace handeye::core {

std::string_view to_string(MaskType type) {
  switch (type) {
    case MaskType::kDotGrid:
      return "dot_grid";
    case MaskType::kModifiedCircleGrid:
      return "modified_circle_grid";
    case MaskType::kChessboard:
      return "chessboard";
  }
  return "unknown";
}

MaskType parse_mask_type(std::string_view name) {
  if (name == "dot_grid") return MaskType::kDotGrid;
  if (name == "modified_circle_grid") return MaskType::kModifiedCircleGrid;
  if (name == "chessboard") return MaskType::kChessboard;
  throw std::invalid_argument("unknown mask type '" + std::string(name) +
                              "' (expected dot_grid, modified_circle_grid or chessboard)");
}

void MaskSpec::validate() const {
  auto fail = [](const std::string& field, double value, const std::string& rule) {
    std::ostringstream os;
    os << "mask." << field << " = " << value << ": " << rule;
    throw std::invalid_argument(os.str());
  };
  const int min_side = type == MaskType::kChessboard ? 3 : 2;
  if (rows < min_side) fail("rows", rows, "must be >= " + std::to_string(min_side));
  if (cols < min_side) fail("cols", cols, "must be >= " + std::to_string(min_side));
  if (!(pitch_m > 0.0) || !std::isfinite(pitch_m)) fail("pitch_m", pitch_m, "must be > 0");
  if (!(dot_diameter_m >= 0.0) || dot_diameter_m >= pitch_m) {
    fail("dot_diameter_m", dot_diameter_m, "must be >= 0 and < pitch_m");
  }
  if (!(origin_dot_diameter_m >= 0.0) || origin_dot_diameter_m >= 2.0 * pitch_m) {
    fail("origin_dot_diameter_m", origin_dot_diameter_m, "must be >= 0 and < 2 * pitch_m");
  }
}

}  // namespace handeye::core
