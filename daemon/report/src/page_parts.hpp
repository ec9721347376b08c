// Pieces of the report page: escaping, numbers, images as data: URIs, the residual SVG. Internal to
// the report module.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "handeye/report/report_data.hpp"
#include "handeye/vision/image.hpp"

namespace handeye::report::detail {

/// Text for HTML content and attribute values (& < > " ' escaped).
std::string esc(std::string_view text);
/// `v` with `decimals` digits after the point ("-" for NaN or infinity).
std::string fixed(double v, int decimals);
std::string base64(const std::vector<unsigned char>& bytes);

/// A JPEG of the image scaled down to at most `max_width_px` wide, as a data: URI. Throws
/// std::runtime_error when the image cannot be encoded.
std::string thumbnail_data_uri(const vision::Image& image, int max_width_px);

/// An SVG in the image's pixel coordinates: the thumbnail (or, with an empty `image_uri`, a grey
/// field of the image's size), each residual drawn from the predicted point along observed minus
/// predicted, `magnification` times its length, and the detected points.
std::string residual_svg(int width_px, int height_px, const std::string& image_uri, const ViewResiduals& residuals,
                         double magnification);

/// A 1-2-5 magnification that draws the 95th percentile of the residual lengths at about
/// `target_px` (at least 1).
double choose_magnification(const std::vector<const ViewResiduals*>& views, double target_px);

/// The embedded assets (cmake/embed.cmake).
std::string_view uplot_js();
std::string_view uplot_css();
std::string_view report_js();
std::string_view report_css();

}  // namespace handeye::report::detail
