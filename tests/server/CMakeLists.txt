# Server room: unit tests of the parts (no process) and integration tests against a real
# articulate3d-server process on 127.0.0.1.
a3d_add_test(test_server_units SOURCES server_units_test.cpp LIBS a3d_server)
# The CLI's --out layout, without a server.
a3d_add_test(test_client_outputs SOURCES client_outputs_test.cpp LIBS a3d_client_outputs a3d_opencv nlohmann_json::nlohmann_json)

# The job store contract against SQLite and a real PostgreSQL server (a throw-away cluster that
# each test process starts from Debian's postgresql packages; see pg_cluster.h).
a3d_add_test(test_job_store SOURCES pg_cluster.cpp job_store_contract_test.cpp LIBS a3d_server)

# Several real server processes sharing one PostgreSQL job store (the deployment mode).
a3d_add_test(test_server_replicas SOURCES server_process.cpp pg_cluster.cpp replicas_test.cpp
  LIBS a3d_server)
add_dependencies(test_server_replicas articulate3d-server)
target_compile_definitions(test_server_replicas PRIVATE
  A3D_SERVER_BINARY="$<TARGET_FILE:articulate3d-server>")

a3d_add_test(test_server_integration
  SOURCES server_process.cpp server_integration_test.cpp server_longevity_test.cpp cli_test.cpp
          model_stages_test.cpp
  LIBS a3d_server a3d_asset PkgConfig::A3D_HTTPLIB PkgConfig::A3D_SQLITE)
add_dependencies(test_server_integration articulate3d-server articulate3d-cli)
target_compile_definitions(test_server_integration PRIVATE
  A3D_SERVER_BINARY="$<TARGET_FILE:articulate3d-server>"
  A3D_CLI_BINARY="$<TARGET_FILE:articulate3d-cli>")

# The Python client against a real server. Debian's python3 carries python3-grpcio; a python3
# earlier on PATH (a pyenv, a venv) may not, so the system interpreter is preferred.
find_program(A3D_SYSTEM_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT A3D_SYSTEM_PYTHON)
  find_program(A3D_SYSTEM_PYTHON python3 REQUIRED)
endif()
if(TARGET a3d_python_stubs)
  add_test(NAME server_python_client
    COMMAND ${A3D_SYSTEM_PYTHON} -m unittest -v test_python_client
    WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR})
  set_tests_properties(server_python_client PROPERTIES TIMEOUT 300 ENVIRONMENT
    "PYTHONPATH=${CMAKE_BINARY_DIR}/python:${PROJECT_SOURCE_DIR}/client/python;A3D_SERVER_BINARY=$<TARGET_FILE:articulate3d-server>;PYTHONDONTWRITEBYTECODE=1")
endif()

# The Python client as a package: a wheel built from client/python alone carries the stubs.
add_test(NAME server_python_package
  COMMAND ${A3D_SYSTEM_PYTHON} -m unittest -v test_python_package
  WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR})
set_tests_properties(server_python_package PROPERTIES TIMEOUT 300 ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")

# Deploy manifests: YAML lint, then the schema-level and cross-reference check.
find_program(A3D_YAMLLINT yamllint REQUIRED)
add_test(NAME server_deploy_yamllint
  COMMAND ${A3D_YAMLLINT} --strict -c ${PROJECT_SOURCE_DIR}/deploy/.yamllint ${PROJECT_SOURCE_DIR}/deploy)
add_test(NAME server_deploy_manifests
  COMMAND ${A3D_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_manifests.py
          ${PROJECT_SOURCE_DIR}/deploy/kubernetes $<TARGET_FILE:articulate3d-server>)
# The replicas of a deployment sharing one PostgreSQL job store.
add_test(NAME server_deploy_manifests_shared
  COMMAND ${A3D_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_manifests.py
          ${PROJECT_SOURCE_DIR}/deploy/kubernetes-shared $<TARGET_FILE:articulate3d-server>)
