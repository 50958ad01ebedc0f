# ilvs-can-sample: prints a deterministic spread of frames from the C++ encoders, one line each, for
# the DBC cross-check (tests/protocol/check_dbc.py). Host-only.
add_executable(ilvs-can-sample can_sample.cpp)
target_link_libraries(ilvs-can-sample PRIVATE ilvs::protocol)
