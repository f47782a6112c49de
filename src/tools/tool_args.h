/// @file tool_args.h
/// Command-line parsing shared by the offline tools (npe_eval, npe_replay, npe_table).
#pragma once

#include <string>

namespace npe {

/// The value given to option argv[i], moving i onto it. If argv[i] is the last argument,
/// calls usage("<option> needs a value"), which must not return (the tool's usage()).
template <class Usage>
std::string optionValue(int argc, char** argv, int& i, Usage&& usage) {
  const std::string option = argv[i];
  if (i + 1 >= argc) usage(option + " needs a value");
  return argv[++i];
}

}  // namespace npe
