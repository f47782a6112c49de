/// @file table_file.h
/// Saving and loading the learned table (M_prior of Alg. 1). Binary, versioned, with a
/// signature of the configuration and model that built it and a trailing checksum.
/// Writes are atomic: a temporary file in the same folder, fsync, rename, fsync folder.
#pragma once

#include "npe_control/core/controller_table.h"

#include <cstdint>
#include <string>
#include <vector>

namespace npe {

/// 8: each element's elastic rows (TableElement::elastic). 7: K and L without the columns of x0's
/// position (lawTheta). 6: the linearisation without the entries the model fixes (dv+/dv, the
/// drag's decay, and d attitude/d yaw: 72 floats per step instead of 78). 5: compact elements (K, L
/// and the state rows' linearisation in float with deviation bounds, no rows of pinned inputs, no
/// dense slack map; about 21 kB instead of 106 kB at N = 10), the Newton rows in float, dv+/dv (the
/// drag) in the linearisation. 4: the Newton rows (double, dense elements). 3: theta holds the
/// disturbance and each element its nominal d* (2: S maps only the inactive state rows; 1: all
/// inactive rows).
constexpr std::uint32_t kTableFileVersion = 8;

/// What the laws solve beyond the settings, in the signature: 1 = the terminal cost turned
/// by the last reference's yaw (MpcProblem::terminalWeight); tables before it carry none. A
/// law of another revision solves another problem, so its table is refused like one of
/// another configuration.
constexpr int kFormulationRevision = 1;

/// FNV-1a signature over everything that shapes an element: horizon, dt, substeps,
/// gravity, vehicle mass and inertia, weights, terminal cost, the formulation's revision,
/// bounds. Two problems with equal signatures build interchangeable elements.
std::uint64_t tableSignature(const MpcProblem& problem);

/// Writes the table's elements (LRU order kept) atomically. Returns false with a one-line
/// reason in *error; the previous file, if any, is then untouched. Not real-time safe.
///
/// The temporary file is "<path>.tmp.<pid>". Before writing, a save removes the stale
/// temporary files of killed savers: siblings named exactly "<basename of path>.tmp.<pid>"
/// (decimal pid) whose process no longer exists (kill(pid, 0) fails with ESRCH). The
/// temporary file of a live process, or of a pid reused since, and every other name are
/// kept. (A saver in another pid namespace sharing the folder looks dead: its temporary
/// file may be removed, and its save then fails without touching the table file.)
bool saveTable(const std::string& path, const ControllerTable& table, const MpcProblem& problem,
               std::string* error);
/// The same for a list of elements; `importances`, if given (one per element), replaces
/// their last_used_s (a snapshot's, while the query thread goes on updating them).
bool saveElements(const std::string& path, const std::vector<const TableElement*>& elements,
                  std::uint32_t next_id, const MpcProblem& problem, std::string* error,
                  const std::vector<double>* importances = nullptr);

/// Reads a table file built for `problem`. A missing, truncated, corrupt (checksum),
/// wrong-version or mismatched (signature, sizes) file is refused: false, a one-line
/// reason in *error, and `elements` left empty. Elements come in the file's LRU order.
/// A path that is not a regular file (device, FIFO, directory) or a file larger than any
/// table of 10000 elements for `problem` could be is refused before it is read.
/// `checksum`, if given, gets the file's verified trailer (what names the contents loaded,
/// e.g. in a query log: table_tools.h).
bool loadTable(const std::string& path, const MpcProblem& problem,
               std::vector<ControllerTable::ElementPtr>& elements, std::uint32_t* next_id,
               std::string* error, std::uint64_t* checksum = nullptr);

/// Loads a file into `table` (which should be empty): false with a reason if refused.
bool loadTableInto(const std::string& path, const MpcProblem& problem, ControllerTable& table,
                   std::string* error, std::uint64_t* checksum = nullptr);

}  // namespace npe
