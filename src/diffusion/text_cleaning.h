// The text half of the CLIP tokenizer: what open_clip's whitespace_clean(basic_clean(text)).lower()
// makes of a prompt (ftfy's repairs of mojibake, character forms, line breaks and control
// characters; HTML unescaping; NFC; whitespace collapsing; Unicode lower-casing), and the Unicode
// character classes the BPE word split asks about. The Unicode facts come from generated tables
// (unicode_tables.inc, written by tools/gen_unicode_tables.py); docs/models.md ("Tokenizer
// fidelity") says which parts of the Python original are reproduced.
#pragma once

#include <string>
#include <string_view>

namespace a3d::diffusion::text {

// Throws kInvalidArgument naming the offset of the first byte that is not UTF-8.
std::u32string decode_utf8(std::string_view text);
std::string encode_utf8(std::u32string_view text);

bool is_letter(char32_t cp);  // general category L*
bool is_number(char32_t cp);  // general category N*
bool is_space(char32_t cp);   // Python's str.isspace()

// whitespace_clean(basic_clean(text)).lower() of the reference.
std::u32string clean_text(const std::u32string& raw);

}  // namespace a3d::diffusion::text
