/// @file markers.h
/// npe/markers of npe_controller (rviz, doc/interfaces.md "npe_controller"): the flown path
/// coloured by the id of the controller that flew it, the table elements' nominal
/// positions, a label, and the reference as received. The query thread feeds the path and
/// the table through buffers it never waits on; the marker timer builds the MarkerArray off
/// the real-time path.
#pragma once

#include "npe_control/core/controller_table.h"
#include "npe_control/core/reference.h"
#include "npe_control/core/supervisor.h"
#include "npe_control/node/realtime_buffer.h"

#include <ros/time.h>
#include <std_msgs/ColorRGBA.h>
#include <visualization_msgs/MarkerArray.h>

#include <Eigen/Core>

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace npe {

/// Colour of a controller id: 0 (intermediate) red, kBaselineId white, elements by a
/// golden-ratio walk over the hues green..magenta so that neighbouring ids differ.
std_msgs::ColorRGBA colourOf(int id);

class MarkerFeed {
 public:
  /// @param controller the controller's name, for the label
  /// @param has_table npe: the label names the serving element and the table's size
  /// @param table_capacity elements the table snapshot holds (table.max_size)
  /// @param path_length flown-path samples kept (the node's path_length)
  MarkerFeed(const std::string& controller, bool has_table, int table_capacity, int path_length);

  // ---- Query thread: no allocation, never waits.
  /// Everything of one tick: the path point (with a valid state), the table (npe), the label.
  void addTick(const Supervisor& supervisor, const TickResult& tick, const OdometryInput& odometry);
  /// The vehicle at tick number `tick` at p, flown by controller `id` (control mode) or
  /// by a safe command (`safe`); one tick in kPathDecimation is kept.
  void addPathPoint(long tick, const Eigen::Vector3d& p, int id, bool safe);
  /// The table's nominal positions, copied when its size changed, an element was added
  /// or markTableChanged() was called, until the marker timer took a copy.
  void updateTable(const ControllerTable& table, bool element_added);
  /// The table changed in a way its size may not show (cleared and refilled).
  void markTableChanged() { table_dirty_ = true; }

  // ---- Marker timer.
  /// Takes the path and table that arrived since the last call.
  void collect();
  /// The four markers (namespaces path, table, label, reference) in `frame` at `stamp`; the
  /// label is of the last addTick().
  void build(const std::string& frame, const ros::Time& stamp, const ReferenceSamples& reference,
             visualization_msgs::MarkerArray& out) const;

  static constexpr int kPathDecimation = 4;  ///< one path sample every this many ticks

 private:
  struct PathSample {
    Eigen::Vector3d p;
    int id;  // the controller id; kSafeId for a safe command
  };
  static constexpr int kSafeId = -2;
  struct TableSnapshot {
    std::vector<Eigen::Vector3d> positions;
    std::vector<std::uint32_t> ids;
  };

  const std::string controller_;
  const bool has_table_;
  // Query thread.
  SpscRing<PathSample, 4096> path_ring_;
  std::unique_ptr<RealtimeToNonRtBuffer<TableSnapshot>> table_out_;
  TableSnapshot table_rt_;  // preallocated scratch
  int last_table_size_ = -1;
  bool table_dirty_ = true;
  std::atomic<int> mode_{static_cast<int>(ControlMode::kNoOdometry)}, id_{kBaselineId};
  std::atomic<int> table_size_{0};
  // Marker timer.
  std::size_t path_length_;
  std::vector<PathSample> path_;
  TableSnapshot table_nrt_;
};

}  // namespace npe
