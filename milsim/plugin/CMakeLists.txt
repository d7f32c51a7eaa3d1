# The hydraulic valve actuator plugin (see README.md in this folder), and the linear transfer-function
# actuator and engine-vibration plugins of the engine-mount rig (models/engine_mount/README.md).
add_library(milsim_hydraulic SHARED common.cc hydraulic_valve.cc linear_actuator.cc register.cc api.cc)
target_include_directories(milsim_hydraulic PRIVATE "${MUJOCO_PKG_DIR}/include")
target_link_libraries(milsim_hydraulic PRIVATE "${MUJOCO_LIBRARY}")
target_compile_options(milsim_hydraulic PRIVATE -Wall -Wextra -Wpedantic -Werror=return-type)
# Installed at site-packages/milsim/plugin/; the mujoco wheel sits at site-packages/mujoco.
set_target_properties(milsim_hydraulic PROPERTIES
  CXX_VISIBILITY_PRESET hidden
  BUILD_RPATH "${MUJOCO_PKG_DIR}"
  INSTALL_RPATH "$ORIGIN/../../mujoco")
install(TARGETS milsim_hydraulic LIBRARY DESTINATION milsim/plugin)

# milsim.plugin._tick (tick.cc): a rig's physics of one control tick in one call from Python, a CPython
# extension against the same libmujoco.
find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
Python_add_library(milsim_tick MODULE tick.cc WITH_SOABI)
target_include_directories(milsim_tick PRIVATE "${MUJOCO_PKG_DIR}/include")
target_link_libraries(milsim_tick PRIVATE "${MUJOCO_LIBRARY}")
target_compile_options(milsim_tick PRIVATE -Wall -Wextra -Werror=return-type)
set_target_properties(milsim_tick PROPERTIES
  OUTPUT_NAME _tick
  CXX_VISIBILITY_PRESET hidden
  BUILD_RPATH "${MUJOCO_PKG_DIR}"
  INSTALL_RPATH "$ORIGIN/../../mujoco")
install(TARGETS milsim_tick LIBRARY DESTINATION milsim/plugin)

# milsim.plugin._rths (rths_kernel.cc): the vectorised vRTHS loop of milsim/rths_batch.py over all its ticks
# in one call (numpy's sums in numpy's order: no fused multiply-add, no fast-math).
Python_add_library(milsim_rths MODULE rths_kernel.cc WITH_SOABI)
target_compile_options(milsim_rths PRIVATE -Wall -Wextra -Wno-psabi -Werror=return-type -O3 -ffp-contract=off
                       -fno-fast-math)
# The reduced mode draws its noise with numpy's own normal generator, random_standard_normal of the static
# libnpyrandom.a that numpy ships for extensions (numpy/random/lib), on the Generators' bit generators.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
          "import numpy, pathlib; print(numpy.get_include()); print(pathlib.Path(numpy.__file__).parent / 'random' / 'lib')"
  OUTPUT_VARIABLE NUMPY_PATHS OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE NUMPY_FOUND_RC)
string(REPLACE "\n" ";" NUMPY_PATHS "${NUMPY_PATHS}")
list(LENGTH NUMPY_PATHS NUMPY_PATHS_COUNT)
if(NOT NUMPY_FOUND_RC EQUAL 0 OR NOT NUMPY_PATHS_COUNT EQUAL 2)
  message(FATAL_ERROR "milsim: numpy was not found by ${Python_EXECUTABLE}")
endif()
list(GET NUMPY_PATHS 0 NUMPY_INCLUDE_DIR)
list(GET NUMPY_PATHS 1 NUMPY_RANDOM_LIB_DIR)
if(NOT EXISTS "${NUMPY_INCLUDE_DIR}/numpy/random/bitgen.h" OR NOT EXISTS "${NUMPY_RANDOM_LIB_DIR}/libnpyrandom.a")
  message(FATAL_ERROR "milsim: numpy's bitgen.h or libnpyrandom.a not found (${NUMPY_INCLUDE_DIR}, ${NUMPY_RANDOM_LIB_DIR})")
endif()
target_include_directories(milsim_rths PRIVATE "${NUMPY_INCLUDE_DIR}")
target_link_libraries(milsim_rths PRIVATE "${NUMPY_RANDOM_LIB_DIR}/libnpyrandom.a" m)
set_target_properties(milsim_rths PROPERTIES OUTPUT_NAME _rths CXX_VISIBILITY_PRESET hidden)
install(TARGETS milsim_rths LIBRARY DESTINATION milsim/plugin)

# milsim.plugin._lockstep (lockstep_kernel.cc): the per-tick vector work of milsim/batch_loop.py's run_lockstep
# in two calls a tick (numpy's operations in numpy's order: no fused multiply-add, no fast-math).
Python_add_library(milsim_lockstep MODULE lockstep_kernel.cc WITH_SOABI)
target_compile_options(milsim_lockstep PRIVATE -Wall -Wextra -Wno-psabi -Werror=return-type -O3 -ffp-contract=off
                       -fno-fast-math)
set_target_properties(milsim_lockstep PROPERTIES OUTPUT_NAME _lockstep CXX_VISIBILITY_PRESET hidden)
install(TARGETS milsim_lockstep LIBRARY DESTINATION milsim/plugin)
