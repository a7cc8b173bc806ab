// CLIP byte-level BPE tokenizer (open_clip 2.7.0 SimpleTokenizer semantics), written from the
// published algorithm: the CLIP word split, the byte→unicode map, BPE merges, start/end ids. The
// text is cleaned first by text_cleaning.h (ftfy subset, HTML unescaping, NFC, lower-casing).
#include "diffusion/tokenizer.h"

#include <algorithm>
#include <array>
#include <cstring>
#include <filesystem>
#include <limits>
#include <queue>
#include <string_view>
#include <unordered_map>

#include <spdlog/spdlog.h>
#include <zlib.h>

#include "core/error.h"
#include "core/utf8.h"
#include "diffusion/text_cleaning.h"

namespace a3d::diffusion {

using text::clean_text;
using text::decode_utf8;
using text::encode_utf8;
using text::is_letter;
using text::is_number;
using text::is_space;

namespace {

constexpr size_t kMergeCount = 49152 - 256 - 2;  // merge lines used after the header line
const std::u32string kSpecialTokens[2] = {U"<start_of_text>", U"<end_of_text>"};

// ---------------------------------------------------------------------------------------------
// Pre-tokenization: <start_of_text>|<end_of_text>|'s|'t|'re|'ve|'m|'ll|'d|[\p{L}]+|[\p{N}]|
// [^\s\p{L}\p{N}]+ with IGNORECASE, alternatives tried in order at each position.

// Case-insensitive equality as the regex module's simple case folding sees it for the ASCII
// letters of the literals (U+017F LONG S folds to 's'; the text is already lower-cased).
bool literal_char_matches(char32_t text_char, char32_t literal) {
  if (text_char == literal) return true;
  if (literal == U's' && text_char == 0x17F) return true;
  return text_char >= U'A' && text_char <= U'Z' && text_char + 32 == literal;
}

size_t match_literal(const std::u32string& text, size_t pos, std::u32string_view literal) {
  if (text.size() - pos < literal.size()) return 0;
  for (size_t k = 0; k < literal.size(); ++k)
    if (!literal_char_matches(text[pos + k], literal[k])) return 0;
  return literal.size();
}

struct PreToken {
  size_t begin, length;
  int special;  // index into kSpecialTokens when the token is exactly one, else -1
};

std::vector<PreToken> split_words(const std::u32string& text) {
  static constexpr std::u32string_view kContractions[] = {U"'s", U"'t", U"'re", U"'ve",
                                                          U"'m", U"'ll", U"'d"};
  std::vector<PreToken> out;
  size_t pos = 0;
  while (pos < text.size()) {
    size_t len = 0;
    int special = -1;
    for (int s = 0; s < 2 && len == 0; ++s) {
      len = match_literal(text, pos, kSpecialTokens[s]);
      if (len > 0 && text.compare(pos, len, kSpecialTokens[s]) == 0) special = s;
    }
    for (const auto& c : kContractions) {
      if (len > 0) break;
      len = match_literal(text, pos, c);
    }
    if (len == 0 && is_letter(text[pos])) {
      while (pos + len < text.size() && is_letter(text[pos + len])) ++len;
    }
    if (len == 0 && is_number(text[pos])) len = 1;
    if (len == 0 && !is_space(text[pos])) {
      auto other = [](char32_t c) { return !is_space(c) && !is_letter(c) && !is_number(c); };
      while (pos + len < text.size() && other(text[pos + len])) ++len;
    }
    if (len == 0) {  // whitespace: no alternative matches here
      ++pos;
      continue;
    }
    out.push_back({pos, len, special});
    pos += len;
  }
  return out;
}

// Byte → stand-in character (GPT-2 table): printable Latin-1 bytes keep their code point, the
// others take U+0100 onwards in byte order.
std::array<char32_t, 256> byte_to_unicode_table() {
  std::array<char32_t, 256> table{};
  std::array<bool, 256> printable{};
  for (int b = 0; b < 256; ++b)
    printable[b] = (b >= 0x21 && b <= 0x7E) || (b >= 0xA1 && b <= 0xAC) || (b >= 0xAE && b <= 0xFF);
  char32_t next = 0x100;
  for (int b = 0; b < 256; ++b) table[b] = printable[b] ? static_cast<char32_t>(b) : next++;
  return table;
}

// The order of the first 256 vocabulary entries: printable bytes first, then the others.
std::array<int, 256> vocabulary_byte_order() {
  std::array<int, 256> order{};
  int n = 0;
  const auto table = byte_to_unicode_table();
  for (int b = 0; b < 256; ++b)
    if (table[b] < 0x100) order[n++] = b;
  for (int b = 0; b < 256; ++b)
    if (table[b] >= 0x100) order[n++] = b;
  return order;
}

std::string read_gzip_file(const std::string& path) {
  if (!std::filesystem::is_regular_file(path))
    not_found("BPE vocabulary '{}' does not exist (expected bpe_simple_vocab_16e6.txt.gz)", path);
  gzFile file = gzopen(path.c_str(), "rb");
  if (file == nullptr) not_found("BPE vocabulary '{}' cannot be opened", path);
  std::string data;
  std::array<char, 1 << 16> buffer;
  while (true) {
    const int n = gzread(file, buffer.data(), static_cast<unsigned>(buffer.size()));
    if (n < 0) {
      int errnum = 0;
      const std::string message = gzerror(file, &errnum);
      gzclose(file);
      invalid_argument("BPE vocabulary '{}' is not a readable gzip file: {}", path, message);
    }
    if (n == 0) break;
    data.append(buffer.data(), static_cast<size_t>(n));
    if (data.size() > (size_t{256} << 20))
      invalid_argument("BPE vocabulary '{}' decompresses to more than 256 MiB", path);
  }
  gzclose(file);
  return data;
}

struct PairHash {
  size_t operator()(uint64_t key) const { return std::hash<uint64_t>()(key * 0x9E3779B97F4A7C15ull); }
};

uint64_t pair_key(int32_t a, int32_t b) { return (uint64_t(uint32_t(a)) << 32) | uint32_t(b); }

}  // namespace

// ---------------------------------------------------------------------------------------------

struct Tokenizer::Tables {
  std::array<std::string, 256> byte_symbol;       // UTF-8 of each byte's stand-in character
  std::unordered_map<std::string, int32_t> ids;   // symbol string → vocabulary id
  // (first, second) → (rank, id of the merged symbol)
  std::unordered_map<uint64_t, std::pair<int32_t, int32_t>, PairHash> merges;
  int32_t next_symbol = 0;  // ids for merge halves that are not vocabulary entries (never output)
  size_t vocab_count = 0;

  void apply_merges(std::vector<int32_t>& word) const;

  int32_t symbol(const std::string& text) {
    auto [it, inserted] = ids.emplace(text, next_symbol);
    if (inserted) ++next_symbol;
    return it->second;
  }
};

// The reference loop: while some adjacent pair is a known merge, take the lowest-ranked one and
// merge all its occurrences in one left-to-right pass (non-overlapping), then look again. Run
// literally that costs O(n²) on long words, so the occurrences live in a heap of (rank, node)
// over a linked list instead; one "pass" pops every entry of the lowest rank and merges them in
// node order. A pass never creates its own pair again (first+second ≠ first, ≠ second), and a
// node's right neighbour only changes when that node merges, so the pass sees exactly the
// pairs the reference pass would.
void Tokenizer::Tables::apply_merges(std::vector<int32_t>& word) const {
  const size_t n = word.size();
  if (n < 2) return;
  constexpr int32_t kNone = -1;
  std::vector<int32_t> next(n), prev(n);
  std::vector<bool> alive(n, true);
  for (size_t i = 0; i < n; ++i) {
    next[i] = i + 1 < n ? static_cast<int32_t>(i + 1) : kNone;
    prev[i] = static_cast<int32_t>(i) - 1;
  }
  using Entry = std::pair<int32_t, int32_t>;  // (rank, left node)
  std::priority_queue<Entry, std::vector<Entry>, std::greater<>> heap;
  auto rank_at = [&](int32_t node, int32_t* result) -> int32_t {
    if (node == kNone || next[node] == kNone) return -1;
    auto it = merges.find(pair_key(word[node], word[next[node]]));
    if (it == merges.end()) return -1;
    if (result) *result = it->second.second;
    return it->second.first;
  };
  auto push = [&](int32_t node) {
    const int32_t r = rank_at(node, nullptr);
    if (r >= 0) heap.emplace(r, node);
  };
  for (size_t i = 0; i + 1 < n; ++i) push(static_cast<int32_t>(i));
  std::vector<int32_t> nodes;
  while (!heap.empty()) {
    const int32_t rank = heap.top().first;
    nodes.clear();
    while (!heap.empty() && heap.top().first == rank) {
      const int32_t node = heap.top().second;
      heap.pop();
      if (alive[node] && rank_at(node, nullptr) == rank) nodes.push_back(node);
    }
    std::sort(nodes.begin(), nodes.end());
    nodes.erase(std::unique(nodes.begin(), nodes.end()), nodes.end());
    for (int32_t node : nodes) {
      int32_t result = 0;
      // Stale after an earlier merge of this pass: the node was consumed as a right half.
      if (!alive[node] || rank_at(node, &result) != rank) continue;
      const int32_t right = next[node];
      word[node] = result;
      alive[right] = false;
      next[node] = next[right];
      if (next[node] != kNone) prev[next[node]] = node;
      push(prev[node]);
      push(node);
    }
  }
  size_t out = 0;
  for (int32_t node = 0; node != kNone; node = next[node]) word[out++] = word[node];
  word.resize(out);
}

Tokenizer Tokenizer::load(const std::string& vocab_gz_path) {
  const std::string data = read_gzip_file(vocab_gz_path);
  std::vector<std::string_view> lines;
  for (size_t pos = 0; pos <= data.size();) {
    size_t end = data.find('\n', pos);
    if (end == std::string::npos) end = data.size();
    lines.emplace_back(data.data() + pos, end - pos);
    if (lines.size() > kMergeCount) break;
    pos = end + 1;
  }
  if (lines.size() < kMergeCount + 1)
    invalid_argument("BPE vocabulary '{}' has {} lines; the CLIP tokenizer needs a header and {} merges",
                     vocab_gz_path, lines.size(), kMergeCount);
  // The lines used must be UTF-8 text (the rest of the file is never read by the reference).
  try {
    (void)decode_utf8(std::string_view(data.data(), lines.back().data() + lines.back().size() - data.data()));
  } catch (const Error&) {
    invalid_argument("BPE vocabulary '{}' is not UTF-8 text", vocab_gz_path);
  }

  auto tables = std::make_shared<Tables>();
  const auto to_unicode = byte_to_unicode_table();
  for (int b = 0; b < 256; ++b) {
    tables->byte_symbol[b].clear();
    append_utf8(tables->byte_symbol[b], to_unicode[b]);
  }
  // Vocabulary in id order; a string listed twice keeps its last id, like the Python dict.
  std::vector<std::string> vocab;
  vocab.reserve(49408);
  const auto order = vocabulary_byte_order();
  for (int b : order) vocab.push_back(tables->byte_symbol[b]);
  for (int b : order) vocab.push_back(tables->byte_symbol[b] + "</w>");
  std::vector<std::pair<std::string, std::string>> merge_pairs;
  merge_pairs.reserve(kMergeCount);
  for (size_t r = 0; r < kMergeCount; ++r) {
    const std::string_view line = lines[r + 1];
    const size_t space = line.find(' ');
    if (space == std::string_view::npos || space == 0 || space + 1 == line.size() ||
        line.find(' ', space + 1) != std::string_view::npos)
      invalid_argument("BPE vocabulary '{}' line {}: expected two space-separated symbols, got '{}'",
                       vocab_gz_path, r + 2, std::string(line.substr(0, 80)));
    merge_pairs.emplace_back(std::string(line.substr(0, space)), std::string(line.substr(space + 1)));
    vocab.push_back(merge_pairs.back().first + merge_pairs.back().second);
  }
  for (const auto& s : kSpecialTokens) vocab.push_back(encode_utf8(s));
  for (size_t id = 0; id < vocab.size(); ++id) tables->ids[vocab[id]] = static_cast<int32_t>(id);
  tables->vocab_count = vocab.size();
  tables->next_symbol = static_cast<int32_t>(vocab.size());
  for (size_t r = 0; r < merge_pairs.size(); ++r) {
    const auto& [a, b] = merge_pairs[r];
    const int32_t first = tables->symbol(a), second = tables->symbol(b);
    tables->merges[pair_key(first, second)] = {static_cast<int32_t>(r), tables->ids.at(a + b)};
  }
  spdlog::info("tokenizer: loaded {} merges, {} vocabulary entries from {}", merge_pairs.size(),
               vocab.size(), vocab_gz_path);
  return Tokenizer(std::move(tables));
}

size_t Tokenizer::vocab_size() const { return tables_->vocab_count; }

namespace {
std::u32string checked_clean_text(const std::string& text) {
  if (text.size() > Tokenizer::kMaxTextBytes)
    invalid_argument("prompt of {} bytes exceeds the tokenizer limit of {} bytes", text.size(),
                     Tokenizer::kMaxTextBytes);
  return clean_text(decode_utf8(text));
}
}  // namespace

std::string Tokenizer::clean(const std::string& text) { return encode_utf8(checked_clean_text(text)); }

std::vector<int64_t> Tokenizer::encode(const std::string& text) const {
  const Tables& t = *tables_;
  const std::u32string cleaned = checked_clean_text(text);
  std::vector<int64_t> ids;
  std::vector<int32_t> word;
  for (const PreToken& token : split_words(cleaned)) {
    if (token.special >= 0) {
      ids.push_back(token.special == 0 ? kStartOfText : kEndOfText);
      continue;
    }
    const std::string bytes = encode_utf8(std::u32string_view(cleaned).substr(token.begin, token.length));
    word.clear();
    for (size_t i = 0; i < bytes.size(); ++i) {
      const std::string& s = t.byte_symbol[static_cast<unsigned char>(bytes[i])];
      word.push_back(t.ids.at(i + 1 < bytes.size() ? s : s + "</w>"));
    }
    t.apply_merges(word);
    for (int32_t id : word) {
      if (id >= static_cast<int32_t>(t.vocab_count))
        internal_error("tokenizer: BPE produced a symbol outside the vocabulary");
      ids.push_back(id);
    }
  }
  return ids;
}

std::vector<std::vector<int64_t>> Tokenizer::tokenize(const std::vector<std::string>& prompts,
                                                      int context_length) const {
  if (context_length < 1)
    invalid_argument("tokenize: context_length must be at least 1, got {}", context_length);
  std::vector<std::vector<int64_t>> rows;
  rows.reserve(prompts.size());
  for (size_t p = 0; p < prompts.size(); ++p) {
    std::vector<int64_t> ids;
    try {
      ids = encode(prompts[p]);
    } catch (const Error& e) {
      rethrow_with_context(e, fmt::format("prompt {}", p));
    }
    std::vector<int64_t> row;
    row.reserve(context_length);
    row.push_back(kStartOfText);
    row.insert(row.end(), ids.begin(), ids.end());
    row.push_back(kEndOfText);
    if (row.size() > static_cast<size_t>(context_length)) {
      row.resize(context_length);
      row.back() = kEndOfText;
    }
    row.resize(context_length, 0);
    rows.push_back(std::move(row));
  }
  return rows;
}

}  // namespace a3d::diffusion
