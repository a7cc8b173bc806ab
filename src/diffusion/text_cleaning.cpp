#include "diffusion/text_cleaning.h"

#include <algorithm>
#include <array>
#include <iterator>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "core/error.h"
#include "core/utf8.h"

namespace a3d::diffusion::text {
namespace {

struct CodeRange {
  char32_t first, last;
};
struct CaseRun {
  char32_t first, last;
  int stride, delta;
};
struct CodeMap {
  char32_t code;
  const char* utf8;
};
struct NamedEntity {
  const char* name;
  const char* utf8;  // some references stand for two code points
};
struct Decomposition {
  char32_t code, first, second;  // second = 0: a singleton
  int recomposes;                // 1 when NFC composes first+second back into code
};
struct ClassRun {
  char32_t first, last;
  int combining_class;
};

// The Unicode facts (categories, case mappings, decompositions, combining classes, HTML entity
// names) as CPython 3.11's databases give them; generated, never edited by hand.
#include "diffusion/unicode_tables.inc"

}  // namespace

// ---------------------------------------------------------------------------------------------
// UTF-8 and character classes

std::u32string decode_utf8(std::string_view text) {
  std::u32string out;
  out.reserve(text.size());
  size_t i = 0;
  while (i < text.size()) {
    const auto b0 = static_cast<unsigned char>(text[i]);
    int extra = 0;
    char32_t cp = 0, min_cp = 0;
    if (b0 < 0x80) {
      out.push_back(b0);
      ++i;
      continue;
    } else if ((b0 & 0xE0) == 0xC0) {
      extra = 1, cp = b0 & 0x1F, min_cp = 0x80;
    } else if ((b0 & 0xF0) == 0xE0) {
      extra = 2, cp = b0 & 0x0F, min_cp = 0x800;
    } else if ((b0 & 0xF8) == 0xF0) {
      extra = 3, cp = b0 & 0x07, min_cp = 0x10000;
    } else {
      invalid_argument("prompt is not valid UTF-8: byte 0x{:02x} at offset {} cannot start a character",
                       b0, i);
    }
    if (i + extra >= text.size())
      invalid_argument("prompt is not valid UTF-8: truncated character at offset {}", i);
    for (int k = 1; k <= extra; ++k) {
      const auto b = static_cast<unsigned char>(text[i + k]);
      if ((b & 0xC0) != 0x80)
        invalid_argument("prompt is not valid UTF-8: byte 0x{:02x} at offset {} is not a continuation byte",
                         b, i + k);
      cp = (cp << 6) | (b & 0x3F);
    }
    if (cp < min_cp || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF))
      invalid_argument("prompt is not valid UTF-8: overlong, surrogate or out-of-range character at offset {}", i);
    out.push_back(cp);
    i += extra + 1;
  }
  return out;
}

std::string encode_utf8(std::u32string_view text) {
  std::string out;
  out.reserve(text.size());
  for (char32_t cp : text) append_utf8(out, cp);
  return out;
}

// The generated tables are only ever trusted to be valid UTF-8; decode without the error path.

namespace {

std::u32string table_text(const char* utf8) { return decode_utf8(utf8); }

template <size_t N>
bool in_ranges(const CodeRange (&ranges)[N], char32_t cp) {
  auto it = std::upper_bound(std::begin(ranges), std::end(ranges), cp,
                             [](char32_t c, const CodeRange& r) { return c < r.first; });
  return it != std::begin(ranges) && cp <= std::prev(it)->last;
}

}  // namespace

bool is_letter(char32_t cp) { return in_ranges(kLetterRanges, cp); }
bool is_number(char32_t cp) { return in_ranges(kNumberRanges, cp); }

// Unicode White_Space plus U+001C..U+001F, i.e. Python's str.isspace(); the two definitions used
// by the reference (`regex` \s and str.strip) differ only on U+001C..U+001F, which the cleaning
// has always removed before either is consulted.
bool is_space(char32_t cp) {
  return (cp >= 0x09 && cp <= 0x0D) || (cp >= 0x1C && cp <= 0x20) || cp == 0x85 || cp == 0xA0 ||
         cp == 0x1680 || (cp >= 0x2000 && cp <= 0x200A) || cp == 0x2028 || cp == 0x2029 ||
         cp == 0x202F || cp == 0x205F || cp == 0x3000;
}

namespace {

bool is_case_ignorable(char32_t cp) { return in_ranges(kCaseIgnorableRanges, cp); }
bool is_cased(char32_t cp) { return in_ranges(kCasedRanges, cp); }

// CPython's Final_Sigma rule: capital sigma lower-cases to final sigma when a cased character
// precedes it and none follows it (case-ignorable characters skipped either way).
char32_t lower_sigma(const std::u32string& text, size_t i) {
  size_t j = i;
  while (j > 0 && is_case_ignorable(text[j - 1])) --j;
  if (j == 0 || !is_cased(text[j - 1])) return 0x3C3;
  size_t k = i + 1;
  while (k < text.size() && is_case_ignorable(text[k])) ++k;
  return k < text.size() && is_cased(text[k]) ? 0x3C3 : 0x3C2;
}

// str.lower(): one-to-one runs, the only one-to-many mapping (U+0130 → "i̇"), final sigma.
void append_lower(std::u32string& out, const std::u32string& text, size_t i) {
  const char32_t cp = text[i];
  if (cp == 0x130) {
    out.push_back(U'i');
    out.push_back(0x307);
    return;
  }
  if (cp == 0x3A3) {
    out.push_back(lower_sigma(text, i));
    return;
  }
  auto it = std::upper_bound(std::begin(kLowercaseRuns), std::end(kLowercaseRuns), cp,
                             [](char32_t c, const CaseRun& r) { return c < r.first; });
  if (it != std::begin(kLowercaseRuns)) {
    const CaseRun& run = *std::prev(it);
    if (cp <= run.last && (cp - run.first) % run.stride == 0) {
      out.push_back(static_cast<char32_t>(static_cast<int64_t>(cp) + run.delta));
      return;
    }
  }
  out.push_back(cp);
}

// ---------------------------------------------------------------------------------------------
// Windows-1252 (the "sloppy" variant ftfy uses: its five unassigned bytes map to U+0081 etc.)

constexpr std::array<char32_t, 32> kCp1252High = {
    0x20AC, 0x81,   0x201A, 0x192,  0x201E, 0x2026, 0x2020, 0x2021, 0x2C6,  0x2030, 0x160,
    0x2039, 0x152,  0x8D,   0x17D,  0x8F,   0x90,   0x2018, 0x2019, 0x201C, 0x201D, 0x2022,
    0x2013, 0x2014, 0x2DC,  0x2122, 0x161,  0x203A, 0x153,  0x9D,   0x17E,  0x178};

char32_t cp1252_decode(unsigned byte) {
  return byte >= 0x80 && byte < 0xA0 ? kCp1252High[byte - 0x80] : byte;
}

// The byte a character would have come from if UTF-8 had been misread as Latin-1 or
// Windows-1252; -1 when neither encoding has the character.
int single_byte_of(char32_t cp) {
  if (cp < 0x100) return static_cast<int>(cp);
  for (unsigned i = 0; i < kCp1252High.size(); ++i)
    if (kCp1252High[i] == cp) return static_cast<int>(0x80 + i);
  return -1;
}

// Decodes one UTF-8 multi-byte sequence from `bytes` at `pos`; returns its length (0 if invalid).
int decode_one_utf8(const std::vector<int>& bytes, size_t pos, char32_t& cp) {
  const int b0 = bytes[pos];
  int extra;
  char32_t min_cp;
  if (b0 >= 0xC2 && b0 <= 0xDF) extra = 1, cp = b0 & 0x1F, min_cp = 0x80;
  else if (b0 >= 0xE0 && b0 <= 0xEF) extra = 2, cp = b0 & 0x0F, min_cp = 0x800;
  else if (b0 >= 0xF0 && b0 <= 0xF4) extra = 3, cp = b0 & 0x07, min_cp = 0x10000;
  else return 0;
  if (pos + extra >= bytes.size()) return 0;
  for (int k = 1; k <= extra; ++k) {
    const int b = bytes[pos + k];
    if (b < 0x80 || b > 0xBF) return 0;
    cp = (cp << 6) | (b & 0x3F);
  }
  if (cp < min_cp || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return 0;
  return extra + 1;
}

// ftfy's fix_encoding, restricted to UTF-8 misread as Latin-1 / Windows-1252. ftfy only acts on
// text its "badness" heuristic flags; here the evidence is a character run that re-encodes to a
// valid multi-byte UTF-8 sequence. Whole-segment re-decoding is tried first (as ftfy does), then
// the sequences are fixed in isolation (ftfy's decode_inconsistent_utf8).
std::u32string fix_mojibake_once(const std::u32string& text) {
  std::vector<int> bytes(text.size());
  bool all_single_byte = true, any_high = false;
  for (size_t i = 0; i < text.size(); ++i) {
    bytes[i] = single_byte_of(text[i]);
    all_single_byte &= bytes[i] >= 0;
    any_high |= text[i] >= 0x80;
  }
  if (!any_high) return text;
  if (all_single_byte) {
    std::u32string decoded;
    bool valid = true, any_multi = false;
    for (size_t i = 0; i < bytes.size() && valid;) {
      if (bytes[i] < 0x80) {
        decoded.push_back(static_cast<char32_t>(bytes[i]));
        ++i;
        continue;
      }
      char32_t cp;
      const int len = decode_one_utf8(bytes, i, cp);
      valid = len > 0;
      any_multi = true;
      decoded.push_back(cp);
      i += len;
    }
    if (valid && any_multi) return decoded;
  }
  std::u32string out;
  out.reserve(text.size());
  for (size_t i = 0; i < text.size();) {
    char32_t cp;
    const int len = bytes[i] >= 0x80 ? decode_one_utf8(bytes, i, cp) : 0;
    bool whole = len > 0;
    for (int k = 0; whole && k < len; ++k) whole = bytes[i + k] >= 0;
    if (whole) {
      out.push_back(cp);
      i += len;
    } else {
      out.push_back(text[i]);
      ++i;
    }
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// NFC (Unicode normalization form C), the last step of each ftfy pass: canonical decomposition,
// canonical ordering of combining marks, canonical composition (UAX #15).

constexpr char32_t kHangulBase = 0xAC00, kHangulL = 0x1100, kHangulV = 0x1161, kHangulT = 0x11A7;
constexpr char32_t kHangulLCount = 19, kHangulVCount = 21, kHangulTCount = 28;
constexpr char32_t kHangulCount = kHangulLCount * kHangulVCount * kHangulTCount;

int combining_class(char32_t cp) {
  auto it = std::upper_bound(std::begin(kCombiningClasses), std::end(kCombiningClasses), cp,
                             [](char32_t c, const ClassRun& r) { return c < r.first; });
  if (it == std::begin(kCombiningClasses)) return 0;
  const ClassRun& run = *std::prev(it);
  return cp <= run.last ? run.combining_class : 0;
}

const Decomposition* find_decomposition(char32_t cp) {
  auto it = std::lower_bound(std::begin(kDecompositions), std::end(kDecompositions), cp,
                             [](const Decomposition& d, char32_t c) { return d.code < c; });
  return it != std::end(kDecompositions) && it->code == cp ? &*it : nullptr;
}

void append_decomposed(std::u32string& out, char32_t cp) {
  if (cp >= kHangulBase && cp < kHangulBase + kHangulCount) {
    const char32_t s = cp - kHangulBase;
    out.push_back(kHangulL + s / (kHangulVCount * kHangulTCount));
    out.push_back(kHangulV + (s % (kHangulVCount * kHangulTCount)) / kHangulTCount);
    if (s % kHangulTCount != 0) out.push_back(kHangulT + s % kHangulTCount);
    return;
  }
  if (const Decomposition* d = find_decomposition(cp)) {
    append_decomposed(out, d->first);
    if (d->second != 0) append_decomposed(out, d->second);
    return;
  }
  out.push_back(cp);
}

// The primary composite of a starter and a following character, or 0.
char32_t compose_pair(char32_t a, char32_t b) {
  if (a >= kHangulL && a < kHangulL + kHangulLCount && b >= kHangulV && b < kHangulV + kHangulVCount)
    return kHangulBase + ((a - kHangulL) * kHangulVCount + (b - kHangulV)) * kHangulTCount;
  if (a >= kHangulBase && a < kHangulBase + kHangulCount && (a - kHangulBase) % kHangulTCount == 0 &&
      b > kHangulT && b < kHangulT + kHangulTCount)
    return a + (b - kHangulT);
  static const auto* pairs = [] {
    auto* table = new std::unordered_map<uint64_t, char32_t>();
    for (const Decomposition& d : kDecompositions)
      if (d.recomposes) (*table)[(uint64_t(d.first) << 32) | d.second] = d.code;
    return table;
  }();
  auto it = pairs->find((uint64_t(a) << 32) | b);
  return it == pairs->end() ? 0 : it->second;
}

std::u32string nfc(const std::u32string& text) {
  bool ascii = true;
  for (char32_t c : text) ascii &= c < 0x80;
  if (ascii) return text;  // ASCII is always in NFC
  std::u32string d;
  d.reserve(text.size());
  for (char32_t c : text) append_decomposed(d, c);
  // Canonical ordering: stable sort of every run of non-starters by combining class.
  for (size_t i = 0; i < d.size();) {
    if (combining_class(d[i]) == 0) {
      ++i;
      continue;
    }
    size_t j = i;
    while (j < d.size() && combining_class(d[j]) != 0) ++j;
    std::stable_sort(d.begin() + i, d.begin() + j,
                     [](char32_t x, char32_t y) { return combining_class(x) < combining_class(y); });
    i = j;
  }
  if (d.empty()) return d;
  // Composition: a character joins the last starter unless a mark of the same or a higher class
  // (or any starter) stands between them.
  size_t starter = 0, out = 1;
  bool has_starter = combining_class(d[0]) == 0;
  int last_class = combining_class(d[0]);
  for (size_t i = 1; i < d.size(); ++i) {
    const char32_t c = d[i];
    const int cls = combining_class(c);
    if (has_starter && (last_class < cls || last_class == 0)) {
      if (const char32_t composite = compose_pair(d[starter], c); composite != 0) {
        d[starter] = composite;
        continue;
      }
    }
    if (cls == 0) {
      starter = out;
      has_starter = true;
    }
    last_class = cls;
    d[out++] = c;
  }
  d.resize(out);
  return d;
}

// ---------------------------------------------------------------------------------------------
// HTML character references

using EntityTable = std::unordered_map<std::u32string, std::u32string>;

// The reference tables are immutable constants; they are built once on first use.
const EntityTable& named_entities() {
  static const auto* table = [] {
    auto* t = new EntityTable();
    for (const auto& e : kHtmlEntities) t->emplace(table_text(e.name), table_text(e.utf8));
    return t;
  }();
  return *table;
}

const EntityTable& ftfy_entities() {
  static const auto* table = [] {
    auto* t = new EntityTable();
    for (const auto& e : kHtmlEntities) {
      const std::u32string name = table_text(e.name);
      if (name.back() == U';') t->emplace(name, table_text(e.utf8));
    }
    for (const auto& e : kFtfyUpperEntities) t->emplace(table_text(e.name), table_text(e.utf8));
    return t;
  }();
  return *table;
}

bool is_ascii_digit(char32_t c) { return c >= U'0' && c <= U'9'; }
bool is_ascii_hex(char32_t c) {
  return is_ascii_digit(c) || (c >= U'a' && c <= U'f') || (c >= U'A' && c <= U'F');
}
bool is_ascii_alnum(char32_t c) {
  return is_ascii_digit(c) || (c >= U'a' && c <= U'z') || (c >= U'A' && c <= U'Z');
}

// html.unescape's numeric reference rule: Windows-1252 for 0x80..0x9F, U+FFFD for 0, surrogates
// and out-of-range values, nothing for the code points HTML forbids.
std::u32string numeric_reference(const std::u32string& digits, int base) {
  uint64_t value = 0;
  bool huge = false;
  for (char32_t c : digits) {
    const unsigned d = is_ascii_digit(c) ? c - U'0' : (c | 0x20) - U'a' + 10;
    value = value * base + d;
    if (value > 0x10FFFF) huge = true, value = 0x110000;
  }
  if (huge || value > 0x10FFFF || (value >= 0xD800 && value <= 0xDFFF)) return U"\uFFFD";
  const auto cp = static_cast<char32_t>(value);
  if (cp == 0) return U"\uFFFD";
  if (cp == 0x0D) return U"\r";
  if (cp >= 0x80 && cp <= 0x9F) return std::u32string(1, cp1252_decode(cp));
  if ((cp >= 0x01 && cp <= 0x08) || cp == 0x0B || (cp >= 0x0E && cp <= 0x1F) || cp == 0x7F ||
      (cp >= 0xFDD0 && cp <= 0xFDEF) || (cp & 0xFFFE) == 0xFFFE)
    return U"";
  return std::u32string(1, cp);
}

// Python's html.unescape.
std::u32string html_unescape(const std::u32string& text) {
  if (text.find(U'&') == std::u32string::npos) return text;
  const auto& names = named_entities();
  std::u32string out;
  out.reserve(text.size());
  size_t i = 0;
  while (i < text.size()) {
    if (text[i] != U'&') {
      out.push_back(text[i++]);
      continue;
    }
    size_t j = i + 1;
    if (j < text.size() && text[j] == U'#') {
      const bool hex = j + 1 < text.size() && (text[j + 1] == U'x' || text[j + 1] == U'X');
      size_t k = j + (hex ? 2 : 1);
      const size_t digits_begin = k;
      while (k < text.size() && (hex ? is_ascii_hex(text[k]) : is_ascii_digit(text[k]))) ++k;
      if (k == digits_begin) {  // "&#" without digits is literal text
        out.push_back(text[i++]);
        continue;
      }
      out += numeric_reference(text.substr(digits_begin, k - digits_begin), hex ? 16 : 10);
      if (k < text.size() && text[k] == U';') ++k;
      i = k;
      continue;
    }
    // [^\t\n\f <&#;]{1,32};?
    size_t k = j;
    while (k < text.size() && k - j < 32) {
      const char32_t c = text[k];
      if (c == U'\t' || c == U'\n' || c == U'\f' || c == U' ' || c == U'<' || c == U'&' ||
          c == U'#' || c == U';')
        break;
      ++k;
    }
    if (k == j) {
      out.push_back(text[i++]);
      continue;
    }
    if (k < text.size() && text[k] == U';') ++k;
    const std::u32string name = text.substr(j, k - j);
    if (auto it = names.find(name); it != names.end()) {
      out += it->second;
    } else {
      bool found = false;
      for (size_t len = name.size() - 1; len > 1 && !found; --len) {
        if (auto p = names.find(name.substr(0, len)); p != names.end()) {
          out += p->second;
          out += name.substr(len);
          found = true;
        }
      }
      if (!found) {
        out.push_back(U'&');
        out += name;
      }
    }
    i = k;
  }
  return out;
}

// ftfy's unescape_html: only complete references "&name;" / "&#123;" are decoded.
std::u32string ftfy_unescape_html(const std::u32string& text) {
  if (text.find(U'&') == std::u32string::npos) return text;
  const auto& names = ftfy_entities();
  std::u32string out;
  size_t i = 0;
  while (i < text.size()) {
    if (text[i] == U'&') {
      size_t j = i + 1;
      if (j < text.size() && text[j] == U'#') ++j;
      size_t k = j;
      while (k < text.size() && is_ascii_alnum(text[k])) ++k;
      if (k > j && k - j <= 24 && k < text.size() && text[k] == U';') {
        const std::u32string ref = text.substr(i, k + 1 - i);
        const std::u32string name = ref.substr(1);
        std::u32string replacement = ref;
        if (auto it = names.find(name); it != names.end()) {
          replacement = it->second;
        } else if (name[0] == U'#') {
          std::u32string decoded = html_unescape(ref);
          if (decoded.find(U';') == std::u32string::npos) replacement = decoded;
        }
        out += replacement;
        i = k + 1;
        continue;
      }
    }
    out.push_back(text[i++]);
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// ftfy.fix_text (defaults), the subset described in docs/models.md

std::u32string fix_character_forms(const std::u32string& text) {
  std::u32string out;
  out.reserve(text.size());
  for (char32_t c : text) {
    if (c >= 0x80 && c <= 0x9F) {  // fix_c1_controls
      c = cp1252_decode(c);
    }
    switch (c) {  // fix_latin_ligatures
      case 0x132: out += U"IJ"; continue;
      case 0x133: out += U"ij"; continue;
      case 0x149: out += U"\u02BCn"; continue;
      case 0x1C4: out += U"D\u017D"; continue;
      case 0x1C5: out += U"D\u017E"; continue;
      case 0x1C6: out += U"d\u017E"; continue;
      case 0x1C7: out += U"LJ"; continue;
      case 0x1C8: out += U"Lj"; continue;
      case 0x1C9: out += U"lj"; continue;
      case 0x1CA: out += U"NJ"; continue;
      case 0x1CB: out += U"Nj"; continue;
      case 0x1CC: out += U"nj"; continue;
      case 0x1F1: out += U"DZ"; continue;
      case 0x1F2: out += U"Dz"; continue;
      case 0x1F3: out += U"dz"; continue;
      case 0xFB00: out += U"ff"; continue;
      case 0xFB01: out += U"fi"; continue;
      case 0xFB02: out += U"fl"; continue;
      case 0xFB03: out += U"ffi"; continue;
      case 0xFB04: out += U"ffl"; continue;
      case 0xFB05: out += U"\u017Ft"; continue;
      case 0xFB06: out += U"st"; continue;
      default: break;
    }
    if (c == 0x3000) {  // fix_character_width
      out.push_back(U' ');
      continue;
    }
    if (c >= 0xFF01 && c <= 0xFF5E) {
      out.push_back(c - 0xFEE0);
      continue;
    }
    if (c >= 0xFF5F && c <= 0xFFEF) {
      auto it = std::lower_bound(std::begin(kWidthMap), std::end(kWidthMap), c,
                                 [](const CodeMap& m, char32_t v) { return m.code < v; });
      if (it != std::end(kWidthMap) && it->code == c) {
        out += table_text(it->utf8);
        continue;
      }
    }
    if (c == 0x2BC || (c >= 0x2018 && c <= 0x201B)) {  // uncurl_quotes
      out.push_back(U'\'');
      continue;
    }
    if (c >= 0x201C && c <= 0x201F) {
      out.push_back(U'"');
      continue;
    }
    out.push_back(c);
  }
  return out;
}

std::u32string fix_line_breaks(const std::u32string& text) {
  std::u32string out;
  out.reserve(text.size());
  for (size_t i = 0; i < text.size(); ++i) {
    const char32_t c = text[i];
    if (c == U'\r' && i + 1 < text.size() && text[i + 1] == U'\n') continue;
    out.push_back(c == U'\r' || c == 0x2028 || c == 0x2029 || c == 0x85 ? U'\n' : c);
  }
  return out;
}

// remove_terminal_escapes (ESC [ digits-and-semicolons letter) and remove_control_chars.
std::u32string remove_escapes_and_controls(const std::u32string& text) {
  std::u32string out;
  out.reserve(text.size());
  for (size_t i = 0; i < text.size(); ++i) {
    if (text[i] == 0x1B && i + 1 < text.size() && text[i + 1] == U'[') {
      size_t k = i + 2;
      while (k < text.size() && (is_ascii_digit(text[k]) || text[k] == U';')) ++k;
      if (k < text.size() && ((text[k] | 0x20) >= U'a' && (text[k] | 0x20) <= U'z')) {
        i = k;
        continue;
      }
    }
    const char32_t c = text[i];
    const bool control = c <= 0x08 || c == 0x0B || (c >= 0x0E && c <= 0x1F) || c == 0x7F ||
                         (c >= 0x206A && c <= 0x206F) || c == 0xFEFF ||
                         (c >= 0xFFF9 && c <= 0xFFFC);
    if (!control) out.push_back(c);
  }
  return out;
}

std::u32string fix_segment(std::u32string text, bool unescape_html) {
  while (true) {
    const std::u32string before = text;
    if (unescape_html) text = ftfy_unescape_html(text);
    while (true) {
      std::u32string fixed = fix_mojibake_once(text);
      if (fixed == text) break;
      text = std::move(fixed);
    }
    text = fix_character_forms(text);
    text = fix_line_breaks(text);
    text = remove_escapes_and_controls(text);
    text = nfc(text);
    if (text == before) return text;
  }
}

// fix_text works line by line; HTML unescaping is switched off from the first line holding '<'.
std::u32string ftfy_fix_text(const std::u32string& text) {
  std::u32string out;
  bool unescape_html = true;
  size_t pos = 0;
  while (pos < text.size()) {
    size_t end = text.find(U'\n', pos);
    end = end == std::u32string::npos ? text.size() : end + 1;
    const std::u32string segment = text.substr(pos, end - pos);
    if (unescape_html && segment.find(U'<') != std::u32string::npos) unescape_html = false;
    out += fix_segment(segment, unescape_html);
    pos = end;
  }
  return out;
}

std::u32string strip(const std::u32string& text) {
  size_t b = 0, e = text.size();
  while (b < e && is_space(text[b])) ++b;
  while (e > b && is_space(text[e - 1])) --e;
  return text.substr(b, e - b);
}

}  // namespace

// whitespace_clean(basic_clean(text)).lower()
std::u32string clean_text(const std::u32string& raw) {
  std::u32string text = strip(html_unescape(html_unescape(ftfy_fix_text(raw))));
  std::u32string collapsed;
  collapsed.reserve(text.size());
  for (size_t i = 0; i < text.size();) {
    if (is_space(text[i])) {
      collapsed.push_back(U' ');
      while (i < text.size() && is_space(text[i])) ++i;
    } else {
      collapsed.push_back(text[i++]);
    }
  }
  collapsed = strip(collapsed);
  std::u32string lowered;
  lowered.reserve(collapsed.size());
  for (size_t i = 0; i < collapsed.size(); ++i) append_lower(lowered, collapsed, i);
  return lowered;
}

}  // namespace a3d::diffusion::text
