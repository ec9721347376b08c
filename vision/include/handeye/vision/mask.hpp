// The calibration mask as detection names it: core's one definition (handeye/core/mask.hpp, with
// the mask frame and the labelling rule), under the names vision's users know.
#pragma once

#include "handeye/core/mask.hpp"

namespace handeye::vision {

using core::MaskSpec;
using core::MaskType;
using core::parse_mask_type;
using core::Polarity;
using core::to_string;

}  // namespace handeye::vision
