# The Blender add-on (client/blender) in headless Blender against a real articulate3d-server on
# loopback. Blender is Debian's `blender` package, which scripts/setup installs for these tests
# only; they carry the CTest label "blender" (`ctest -L blender`, or `-LE blender` to leave them
# out). Each test is one Blender process running test cases of test_addon.py, each with its own
# server; installing the zip goes to a user-scripts folder inside the build tree.
find_program(A3D_BLENDER blender)
if(NOT A3D_BLENDER)
  message(WARNING "blender not found (scripts/setup installs it): the Blender add-on tests will fail")
  add_test(NAME blender_addon_needs_blender
    COMMAND sh -c "echo 'blender is not installed: run scripts/setup (Debian package blender)' >&2; exit 1")
  set_tests_properties(blender_addon_needs_blender PROPERTIES LABELS blender)
  return()
endif()
if(NOT TARGET a3d_blender_addon)
  message(WARNING "no grpc_python_plugin: the Blender add-on cannot be packaged or tested")
  return()
endif()

# a3d_blender_test(NAME SCRIPT [TEST CASES...])
function(a3d_blender_test name script)
  set(home ${CMAKE_CURRENT_BINARY_DIR}/user/${name})
  add_test(NAME blender_addon_${name}
    COMMAND ${A3D_BLENDER} -b --factory-startup --python-exit-code 1
            --python ${CMAKE_CURRENT_SOURCE_DIR}/${script} -- ${ARGN})
  set_tests_properties(blender_addon_${name} PROPERTIES LABELS blender TIMEOUT 600 ENVIRONMENT
    "A3D_ADDON_ZIP=${A3D_BLENDER_ADDON_ZIP};A3D_SERVER_BINARY=$<TARGET_FILE:articulate3d-server>;A3D_SHARED_DIR_DEFAULT=${A3D_SHARED_DIR_DEFAULT};BLENDER_USER_SCRIPTS=${home}/scripts;BLENDER_USER_CONFIG=${home}/config;PYTHONDONTWRITEBYTECODE=1")
endfunction()

a3d_blender_test(clip_fox test_addon.py ClipMode.test_numpy_alias_is_restored_for_the_importer ClipMode.test_fox
                 Preview)
a3d_blender_test(clip_quaternius_sheep test_addon.py ClipMode.test_quaternius_sheep)
a3d_blender_test(cancel_and_reattach test_addon.py ClipMode.test_cancel_ends_the_job_cancelled
                 ClipMode.test_reattach_follows_the_job_from_its_last_event
                 ConnectionLoss)
a3d_blender_test(image_mode test_addon.py ImageMode)
a3d_blender_test(errors test_addon.py Errors Environment Tls)
a3d_blender_test(text_mode_tiny test_addon.py TextMode)
a3d_blender_test(python_packages test_environment.py)
