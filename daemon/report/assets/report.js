// The calibration report's plots: reads the figures the program embedded (script#report-data) and
// draws them with uPlot. Logs nothing: any console line is a defect the browser test catches.
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("report-data").textContent);
  var AXIS_COLOURS = ["#d62728", "#2ca02c", "#1f77b4"];
  var AXIS_NAMES = ["x", "y", "z"];
  var WIDTH = 560;
  var HEIGHT = 260;
  var drawn = [];  // plot containers, in the order drawn

  function container(id) {
    return document.getElementById(id);
  }

  // Where each plot's drawing (its canvas) ended up on the page, in CSS pixels from the page's
  // top left: for a reader of a screenshot (the browser test).
  function recordPlacement(el) {
    var canvas = el.querySelector("canvas");
    var r = (canvas || el).getBoundingClientRect();
    el.setAttribute("data-rect", [r.left + window.scrollX, r.top + window.scrollY, r.width, r.height]
      .map(Math.round).join(","));
  }

  // One line per axis against the number of views; `log`: logarithmic y (standard deviations).
  function axisLines(id, title, unit, xs, perAxis, log) {
    var el = container(id);
    if (!el) return;
    var series = [{ label: "views" }];
    for (var a = 0; a < 3; ++a) {
      series.push({ label: AXIS_NAMES[a], stroke: AXIS_COLOURS[a], width: 2, spanGaps: false,
        value: function (u, v) { return v == null ? "-" : v.toPrecision(4) + " " + unit; } });
    }
    var opts = {
      width: WIDTH, height: HEIGHT, title: title,
      scales: { x: { time: false }, y: log ? { distr: 3 } : {} },
      axes: [{ label: "views used" }, { label: unit, size: 70 }],
      series: series, legend: { live: false },
    };
    new uPlot(opts, [xs].concat(perAxis), el);
    drawn.push(el);
  }

  function rmsBars(id, views, rms) {
    var el = container(id);
    if (!el) return;
    var top = Math.max.apply(null, rms.concat([0.1])) * 1.15;
    var opts = {
      width: WIDTH * 2 - 40, height: HEIGHT, title: "reprojection RMS per view (the solver's)",
      scales: { x: { time: false, range: [views[0] - 0.7, views[views.length - 1] + 0.7] }, y: { range: [0, top] } },
      axes: [{ label: "view (session index)", incrs: [1, 2, 5, 10, 20, 50] }, { label: "px", size: 60 }],
      legend: { live: false },
      series: [{ label: "view" }, {
        label: "RMS", stroke: "#1f77b4", fill: "rgba(31,119,180,0.55)",
        paths: uPlot.paths.bars({ size: [0.6, 60] }), points: { show: false },
        value: function (u, v) { return v == null ? "-" : v.toFixed(3) + " px"; },
      }],
    };
    new uPlot(opts, [views, rms], el);
    drawn.push(el);
  }

  // Flange positions seen from above (x-y) or from the side (x-z), base frame, mm.
  function poseScatter(id, title, poses, i, j) {
    var el = container(id);
    if (!el) return;
    var names = ["x", "y", "z"];
    var facets = [{ scale: "x", auto: true }, { scale: "y", auto: true }];
    var series = [{}];
    var frames = [null];
    // Markers: uPlot's points path filled with `fill` and outlined `width` px; a line: the visiting order.
    function add(label, set, colour, size, fill, width, line) {
      if (!set || set.x.length === 0) return;
      series.push(line
        ? { label: label, stroke: colour, width: 1, paths: uPlot.paths.linear(), points: { show: false }, facets: facets }
        : { label: label, stroke: colour, fill: fill, width: width, paths: uPlot.paths.points(),
            points: { show: false, size: size, width: width }, facets: facets });
      frames.push([set[names[i]], set[names[j]]]);
    }
    add("planned", poses.planned, "#ff7f0e", 14, "rgba(255,255,255,0)", 2, false);
    add("visiting order", poses.visited, "#9ab", 0, null, 1, true);
    add("visited", poses.visited, "#1f77b4", 8, "#1f77b4", 0, false);
    add("mask origin", poses.mask, "#2ca02c", 11, "#2ca02c", 0, false);
    add("camera origin", poses.camera, "#2ca02c", 11, "#2ca02c", 0, false);
    // A margin around the extremes, so that no marker is cut by the frame.
    function padded(u, min, max) {
      var d = max - min || Math.abs(max) || 1;
      return [min - 0.08 * d, max + 0.08 * d];
    }
    var opts = {
      mode: 2, width: WIDTH, height: HEIGHT + 60, title: title,
      scales: { x: { time: false, range: padded }, y: { range: padded } },
      axes: [{ label: names[i] + " (mm)" }, { label: names[j] + " (mm)", size: 70 }],
      series: series, legend: { live: false },
    };
    new uPlot(opts, frames, el);
    drawn.push(el);
  }

  var c = data.convergence;
  if (c && c.views.length > 0) {
    axisLines("conv-t", "translation: estimate minus final", "mm", c.views, c.translation_change_mm, false);
    axisLines("conv-r", "rotation: estimate minus final (about " + (data.camera_axes || "flange") + " axes)", "deg", c.views, c.rotation_change_deg, false);
    axisLines("sd-t", "translation standard deviation", "mm", c.views, c.translation_stddev_mm, true);
    axisLines("sd-r", "rotation standard deviation", "deg", c.views, c.rotation_stddev_deg, true);
  }
  if (data.view_rms && data.view_rms.view.length > 0) rmsBars("rms", data.view_rms.view, data.view_rms.rms_px);
  if (data.poses && data.poses.visited && data.poses.visited.x.length > 0) {
    poseScatter("pose-xy", "flange positions from above (base x-y)", data.poses, 0, 1);
    poseScatter("pose-xz", "flange positions from the side (base x-z)", data.poses, 0, 2);
  }
  // uPlot sizes its canvases when it commits (after this script): measure in the next task.
  setTimeout(function () {
    drawn.forEach(recordPlacement);
    document.body.setAttribute("data-page-height", String(document.documentElement.scrollHeight));
  }, 0);
})();
