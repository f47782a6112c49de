/// @file table_tools.h
/// Offline work on table files (npe_table, doc/interfaces.md "npe_table"): what a table
/// holds (info), the union of tables learned on several flights (merge), and pruning a table
/// against the queries of recorded flights (compact), with the query log npe_eval writes
/// (--record-queries). Setup-time code: allocates, not real-time safe.
#pragma once

#include "npe_control/core/controller_table.h"
#include "npe_control/core/mpc_problem.h"

#include <cstdint>
#include <string>
#include <vector>

namespace npe {

// ---------------------------------------------------------------------------
// Table file header
// ---------------------------------------------------------------------------

/// The fixed header of a table file (table_file.h): read without a configuration, so that a
/// file of another configuration can still be named and its signature shown.
struct TableHeader {
  std::uint32_t version = 0;
  std::uint64_t signature = 0;
  std::uint32_t horizon = 0, theta_size = 0, rows = 0, count = 0, next_id = 0;
  std::uint64_t file_bytes = 0;  ///< the file's size
  /// The file's trailer as stored (FNV-1a of every byte before it): names this file's
  /// contents, e.g. in a query log of a flight that loaded it.
  std::uint64_t checksum = 0;
};

/// Reads the header of the table file `path` (its first 40 bytes) and its trailer. False
/// with a one-line reason (naming the path) if the file cannot be opened, is not a regular
/// file, is too short or is not a table file. The checksum is read, not verified, and the
/// elements are not checked (loadTable() does both).
bool readTableHeader(const std::string& path, TableHeader* header, std::string* error);

/// "0x" and 16 hex digits.
std::string signatureHex(std::uint64_t signature);

// ---------------------------------------------------------------------------
// Query log (npe_eval --record-queries)
// ---------------------------------------------------------------------------

/// One query the controller made to the table at a tick: the state, the references
/// r1..rN (12 N) and the disturbance estimate, at the tick's time, and what flew the tick.
struct TableQuery {
  double t_s = 0.0;
  Vector12 x0 = Vector12::Zero();
  Eigen::VectorXd refs;  ///< 12 N
  Vector6 d = Vector6::Zero();
  /// Id of the table element whose command flew the tick (a valid one, or a nearly valid
  /// one: validity.near_eps); 0 if the intermediate controller flew it.
  std::uint32_t flown_by = 0;
};

/// Query log file, little-endian binary (doc/interfaces.md "Query log"):
///   "NPEQUERY" (8 bytes), uint32 version (2), uint64 table signature of the problem,
///   uint32 horizon N, uint32 state size (12), uint32 reference size (12 N),
///   uint32 disturbance size (6), uint64 record count n, uint64 flown-from checksum (the
///   trailer of the table file the flight started from, TableHeader::checksum; 0: none),
///   n records of (1 + 12 + 12 N + 6 + 1) doubles: t, x0, r1..rN, d, flown_by,
///   uint64 FNV-1a checksum of every byte before it.
constexpr std::uint32_t kQueryLogVersion = 2;

/// Writes `queries` atomically (temporary file, rename), recorded on a flight that started
/// from the table file whose checksum is `flown_from` (0: from an empty table). False with
/// a one-line reason.
bool saveQueryLog(const std::string& path, const std::vector<TableQuery>& queries,
                  const MpcProblem& problem, std::string* error, std::uint64_t flown_from = 0);

/// Reads a query log recorded for `problem` (and, if `flown_from` is given, the checksum of
/// the table the flight started from). A missing, truncated or corrupt (checksum) file,
/// another version, a mismatch (signature, horizon, sizes) or a bad record (non-finite, an
/// element id that is not an integer in [0, 2^32)) is refused: false, a one-line reason
/// naming the path, and `queries` left empty.
bool loadQueryLog(const std::string& path, const MpcProblem& problem,
                  std::vector<TableQuery>& queries, std::string* error,
                  std::uint64_t* flown_from = nullptr);

// ---------------------------------------------------------------------------
// info
// ---------------------------------------------------------------------------

struct TableInfo {
  TableHeader header;
  int elements = 0;
  std::size_t bytes_min = 0, bytes_max = 0, bytes_total = 0;  ///< TableElement::bytes()
  /// Distinct active sets (sorted rows) and how many elements have each, most shared first.
  struct ActiveSet {
    std::vector<int> rows;
    int elements = 0;
  };
  std::vector<ActiveSet> active_sets;
  /// active_rows_histogram[k]: elements with k active rows.
  std::vector<int> active_rows_histogram;
  int active_state_rows_total = 0, active_input_rows_total = 0;
  /// Spread of the nominal points: per entry of x0* (12), d* (6) and the first reference
  /// step r1* (7, kRefIndex): min, max, mean, standard deviation.
  struct Spread {
    double min = 0.0, max = 0.0, mean = 0.0, std = 0.0;
  };
  std::vector<Spread> x0, d, r1;
  /// Distance of each nominal x0* to its nearest other nominal x0* (2-norm over the 12
  /// entries): median and max; 0 with fewer than two elements.
  double nearest_median = 0.0, nearest_max = 0.0;
};

/// Statistics of `elements` (in file order) with the file's header.
TableInfo tableInfo(const std::vector<ControllerTable::ElementPtr>& elements,
                    const TableHeader& header, const MpcProblem& problem);

// ---------------------------------------------------------------------------
// merge
// ---------------------------------------------------------------------------

struct MergeOptions {
  /// Two elements with the same active set whose nominal points (x0*, r*, d*) differ by at
  /// most this in every entry are duplicates.
  double same_point_tol = 1e-6;
  /// Also drop an element whose nominal point a kept element with the same active set is
  /// valid at (ControllerTable::validAt).
  bool drop_served = true;
};

struct MergeStats {
  int input = 0;       ///< elements read
  int same_point = 0;  ///< dropped: same active set and nominal point as a kept one
  int served = 0;      ///< dropped: their nominal point served by a kept one
  int output = 0;      ///< elements kept
};

/// Union of `sources` (each a table's elements in LRU order, the first table first): the
/// elements of every source in order, less the duplicates of earlier kept elements
/// (MergeOptions), renumbered 1, 2, ... in that order. Moves the kept elements out of
/// `sources` into the result. `table` is a scratch table of `problem` (its validAt()).
std::vector<ControllerTable::ElementPtr> mergeElements(
    std::vector<std::vector<ControllerTable::ElementPtr>>& sources, ControllerTable& table,
    const MergeOptions& options, MergeStats* stats);

// ---------------------------------------------------------------------------
// compact
// ---------------------------------------------------------------------------

struct CompactStats {
  long queries = 0;  ///< recorded queries
  long served = 0;   ///< queries some element of the input table is valid at
  long checks = 0;   ///< validity checks run
  int input = 0;     ///< elements before
  int serving = 0;   ///< elements valid at some query
  int output = 0;    ///< elements kept
  /// Served queries no kept element is valid at, the validity tests re-run after the cover
  /// (0 unless the tests disagree with themselves), and the checks of the kept elements
  /// (checks: those of the valid sets and of the other elements).
  long lost = 0, verify_checks = 0;
};

/// For every query, the indices (into `elements`) of the elements valid there (validAt).
std::vector<std::vector<int>> validSets(const std::vector<ControllerTable::ElementPtr>& elements,
                                        const std::vector<TableQuery>& queries,
                                        ControllerTable& table, long* checks = nullptr);

/// Greedy set cover: indices (ascending) of a subset of the `num_elements` elements such
/// that every query with a nonempty valid set has one of them in it. Each step takes the
/// element covering the most queries not yet covered (among equals, preferably the lowest
/// index, i.e. the most recently used).
std::vector<int> greedyCover(const std::vector<std::vector<int>>& valid_sets, int num_elements);

/// Keeps the elements of `elements` (in their order, ids kept) that the greedy cover of the
/// queries chooses; the others are freed. `table` is a scratch table of the problem.
/// sample 1: the valid sets of every query (validSets) and their greedy cover, then the
/// validity tests of the kept elements re-run on every served query (CompactStats::lost).
/// sample K > 1 (faster, a larger table): the greedy cover of every K-th query's valid set,
/// then every query is checked against the kept elements, and one none of them serves but
/// another element does adds the one of those that serves the most sampled queries. Either
/// way every query some element serves is served by a kept element.
void compactElements(std::vector<ControllerTable::ElementPtr>& elements,
                     const std::vector<TableQuery>& queries, ControllerTable& table,
                     CompactStats* stats, int sample = 1);

/// Keeps the elements of `elements` (in their order, ids kept) that flew some recorded
/// tick (TableQuery::flown_by); the others are freed. For queries recorded on flights that
/// started from this very table (the ids are its elements'; npe_table compact --by use
/// checks the logs' flown-from checksum): such a flight flown again from the result meets
/// the same elements wherever it stays on its path, and no element it used is missing.
/// stats: queries, served (ticks flown by one of `elements`), input, serving = output;
/// no validity test is run (checks, lost, verify_checks 0).
void keepUsedElements(std::vector<ControllerTable::ElementPtr>& elements,
                      const std::vector<TableQuery>& queries, CompactStats* stats);

}  // namespace npe
