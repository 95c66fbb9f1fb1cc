//! The integration tests, one binary: each file of tests/suite/ is a module
//! here. One binary links once (the separate binaries were a quarter of the
//! test command's build) and its tests share the harness's threads, so a
//! long test runs beside the short ones instead of after them.
use granflow_suite as common;

mod architecture;
mod bad_input;
mod calibration;
mod deck_cli;
mod dump_reader;
mod engine_kernels;
mod fuzz_cli;
mod fuzz_dump;
mod fuzz_scene;
mod golden;
mod integrator_order;
mod lammps_chaotic;
mod lammps_details;
mod lammps_extreme;
mod lammps_verify;
mod liggghts_verify;
mod measure_native;
mod one_frame_stop;
mod reference_inputs;
mod restart;
mod scene_files;
mod stability;
mod verification;
