# CLIP tokenizer: parity with the reference ids, the cleaning subset, the BPE loop, bad input.
find_package(ZLIB REQUIRED)
a3d_add_test(test_tokenizer SOURCES tokenizer_test.cpp LIBS a3d_diffusion ZLIB::ZLIB)

# The Unicode tables (src/diffusion/unicode_tables.inc) must be what the generator derives from
# Python's own data (str.lower, unicodedata, html.entities) — the facts the reference runs on.
# The NFC/lower() cases the C++ test reads are checked the same way.
find_program(A3D_DEBIAN_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT A3D_DEBIAN_PYTHON3)
  find_program(A3D_DEBIAN_PYTHON3 NAMES python3 REQUIRED)
endif()
add_test(NAME tokenizer_unicode_tables_match_python
         COMMAND ${A3D_DEBIAN_PYTHON3} ${PROJECT_SOURCE_DIR}/tools/gen_unicode_tables.py
                 --check ${PROJECT_SOURCE_DIR}/src/diffusion/unicode_tables.inc
                 ${CMAKE_CURRENT_SOURCE_DIR}/nfc_cases.txt)
