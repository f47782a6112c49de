#include "npe_control/node/markers.h"

#include <cmath>
#include <cstdio>

namespace npe {
namespace {

// Header, namespace, type and identity pose of one of the node's markers (action ADD).
void startMarker(visualization_msgs::Marker& m, const std::string& frame, const ros::Time& stamp,
                 const char* ns, int type) {
  m.header.frame_id = frame;
  m.header.stamp = stamp;
  m.ns = ns;
  m.id = 0;
  m.type = type;
  m.action = visualization_msgs::Marker::ADD;
  m.pose.orientation.w = 1.0;
}

geometry_msgs::Point point(const Eigen::Vector3d& p) {
  geometry_msgs::Point q;
  q.x = p.x(), q.y = p.y(), q.z = p.z();
  return q;
}

}  // namespace

std_msgs::ColorRGBA colourOf(int id) {
  std_msgs::ColorRGBA c;
  c.a = 1.0f;
  if (id == 0) {
    c.r = 1.0f, c.g = 0.1f, c.b = 0.1f;
    return c;
  }
  if (id < 0) {
    c.r = c.g = c.b = 0.9f;
    return c;
  }
  const double h = 0.2 + 0.7 * std::fmod(0.618033988749895 * id, 1.0);  // hue in [0.2, 0.9)
  const double s = 0.9, v = 1.0;
  const int i = static_cast<int>(h * 6.0);
  const double f = h * 6.0 - i, p = v * (1 - s), q = v * (1 - f * s), t = v * (1 - (1 - f) * s);
  double r = 0, g = 0, b = 0;
  switch (i % 6) {
    case 0:
      r = v, g = t, b = p;
      break;
    case 1:
      r = q, g = v, b = p;
      break;
    case 2:
      r = p, g = v, b = t;
      break;
    case 3:
      r = p, g = q, b = v;
      break;
    case 4:
      r = t, g = p, b = v;
      break;
    default:
      r = v, g = p, b = q;
      break;
  }
  c.r = static_cast<float>(r), c.g = static_cast<float>(g), c.b = static_cast<float>(b);
  return c;
}

MarkerFeed::MarkerFeed(const std::string& controller, bool has_table, int table_capacity,
                       int path_length)
    : controller_(controller),
      has_table_(has_table),
      path_length_(static_cast<std::size_t>(path_length)) {
  const std::size_t cap = static_cast<std::size_t>(table_capacity);
  TableSnapshot empty;
  empty.positions.reserve(cap);
  empty.ids.reserve(cap);
  table_out_ = std::make_unique<RealtimeToNonRtBuffer<TableSnapshot>>(empty);
  table_rt_ = empty;
  table_rt_.positions.reserve(cap);
  table_rt_.ids.reserve(cap);
  table_nrt_.positions.reserve(cap);
  table_nrt_.ids.reserve(cap);
  path_.reserve(path_length_);
}

void MarkerFeed::addTick(const Supervisor& supervisor, const TickResult& tick,
                         const OdometryInput& odometry) {
  if (const NpeScheduler* npe = supervisor.controller().scheduler()) {
    updateTable(npe->table(), tick.control.element_added);
    table_size_.store(npe->table().size(), std::memory_order_relaxed);
  }
  mode_.store(static_cast<int>(tick.mode), std::memory_order_relaxed);
  id_.store(tick.control.controller_id, std::memory_order_relaxed);
  if (odometry.have_good)
    addPathPoint(supervisor.counters().ticks, odometry.x.segment<3>(kPx),
                 tick.control.controller_id, tick.mode != ControlMode::kControl);
}

void MarkerFeed::addPathPoint(long tick, const Eigen::Vector3d& p, int id, bool safe) {
  if (tick % kPathDecimation == 0) path_ring_.push(PathSample{p, safe ? kSafeId : id});
}

void MarkerFeed::updateTable(const ControllerTable& table, bool element_added) {
  const int size = table.size();
  if (size != last_table_size_ || element_added) table_dirty_ = true;
  last_table_size_ = size;
  if (!table_dirty_) return;
  table_rt_.positions.clear();
  table_rt_.ids.clear();
  for (const auto& e : table.elements()) {
    if (table_rt_.positions.size() == table_rt_.positions.capacity()) break;
    table_rt_.positions.push_back(e->x0.segment<3>(kPx));
    table_rt_.ids.push_back(e->id);
  }
  if (table_out_->tryWriteFromRT(table_rt_)) table_dirty_ = false;
}

void MarkerFeed::collect() {
  PathSample p;
  while (path_ring_.pop(p)) {
    if (path_.size() >= path_length_) path_.erase(path_.begin());
    path_.push_back(p);
  }
  table_out_->readIfNew(table_nrt_);
}

void MarkerFeed::build(const std::string& frame, const ros::Time& stamp,
                       const ReferenceSamples& reference,
                       visualization_msgs::MarkerArray& out) const {
  out.markers.resize(4);
  auto& path = out.markers[0];
  startMarker(path, frame, stamp, "path", visualization_msgs::Marker::LINE_LIST);
  path.scale.x = 0.02;
  path.points.clear();
  path.colors.clear();
  for (std::size_t i = 1; i < path_.size(); ++i) {
    std_msgs::ColorRGBA c = colourOf(path_[i].id);
    if (path_[i].id == kSafeId) c.r = c.g = c.b = 0.4f, c.a = 1.0f;  // safe command: grey
    path.points.push_back(point(path_[i - 1].p));
    path.points.push_back(point(path_[i].p));
    path.colors.push_back(c);
    path.colors.push_back(c);
  }
  if (path.points.empty()) path.action = visualization_msgs::Marker::DELETE;

  auto& table = out.markers[1];
  startMarker(table, frame, stamp, "table", visualization_msgs::Marker::SPHERE_LIST);
  table.scale.x = table.scale.y = table.scale.z = 0.06;
  table.points.clear();
  table.colors.clear();
  for (std::size_t i = 0; i < table_nrt_.positions.size(); ++i) {
    table.points.push_back(point(table_nrt_.positions[i]));
    std_msgs::ColorRGBA c = colourOf(static_cast<int>(table_nrt_.ids[i]));
    c.a = 0.8f;
    table.colors.push_back(c);
  }
  if (table.points.empty()) table.action = visualization_msgs::Marker::DELETE;

  auto& text = out.markers[2];
  startMarker(text, frame, stamp, "label", visualization_msgs::Marker::TEXT_VIEW_FACING);
  if (!path_.empty()) {
    text.pose.position = point(path_.back().p);
    text.pose.position.z += 0.35;
  }
  text.scale.z = 0.09;
  const int id = id_.load();
  const auto mode = static_cast<ControlMode>(mode_.load());
  text.color = colourOf(id);
  char line[128];
  if (mode != ControlMode::kControl)
    std::snprintf(line, sizeof(line), "%s: SAFE (mode %d)", controller_.c_str(),
                  static_cast<int>(mode));
  else if (has_table_)
    std::snprintf(line, sizeof(line), "%s: %s %d | table %d", controller_.c_str(),
                  id == 0 ? "intermediate" : "element", id, table_size_.load());
  else
    std::snprintf(line, sizeof(line), "%s", controller_.c_str());
  text.text = line;

  // The reference as received (r1..rN), green.
  auto& ref = out.markers[3];
  startMarker(ref, frame, stamp, "reference", visualization_msgs::Marker::SPHERE_LIST);
  ref.scale.x = ref.scale.y = ref.scale.z = 0.04;
  ref.color.g = 0.9f, ref.color.r = 0.2f, ref.color.b = 0.2f;
  ref.color.a = 0.9f;
  ref.points.clear();
  for (int k = 0; k < reference.count; ++k) ref.points.push_back(point(reference.position_m[k]));
  if (ref.points.empty()) ref.action = visualization_msgs::Marker::DELETE;
}

}  // namespace npe
