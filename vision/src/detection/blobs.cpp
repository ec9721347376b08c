#include "blobs.hpp"

#include <algorithm>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

namespace handeye::vision::detail {

namespace {

cv::Ptr<cv::SimpleBlobDetector> make_blob_detector(bool dark, double image_area_px, int points) {
  cv::SimpleBlobDetector::Params params;
  params.blobColor = dark ? 0 : 255;
  params.filterByColor = true;
  params.minThreshold = 20;
  params.maxThreshold = 236;
  params.thresholdStep = 24;
  params.minRepeatability = 2;
  params.minDistBetweenBlobs = 3;
  params.filterByArea = true;
  params.minArea = 6;
  params.maxArea = static_cast<float>(std::max(100.0, 3.2 * image_area_px / points));
  params.filterByCircularity = false;
  params.filterByInertia = true;
  params.minInertiaRatio = 0.05f;
  params.filterByConvexity = true;
  params.minConvexity = 0.85f;
  return cv::SimpleBlobDetector::create(params);
}

}  // namespace

BlobSet find_blobs(const cv::Mat& gray, const MaskSpec& mask, bool dark, double scale) {
  cv::Mat img;
  if (scale < 1.0) {
    cv::resize(gray, img, cv::Size(), scale, scale, cv::INTER_AREA);
  } else {
    // A light blur keeps sensor noise from breaking the thresholded images into specks (faster
    // blob search); centres are refined on the original image.
    cv::GaussianBlur(gray, img, cv::Size(3, 3), 0.0);
  }
  auto detector = make_blob_detector(dark, static_cast<double>(img.total()), mask.point_count());
  std::vector<cv::KeyPoint> blobs;
  detector->detect(img, blobs);
  BlobSet out;
  out.scale = scale;
  for (auto kp : blobs) {
    out.search_px.push_back(kp.pt);
    const cv::Point2d q = search_to_full_px(kp.pt, scale);
    kp.pt = cv::Point2f(static_cast<float>(q.x), static_cast<float>(q.y));
    kp.size = static_cast<float>(kp.size / scale);
    out.full_px.push_back(kp);
  }
  return out;
}

}  // namespace handeye::vision::detail
