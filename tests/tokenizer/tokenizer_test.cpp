// CLIP tokenizer: exact parity with the reference ids, the truncation/padding rule, the cleaning
// steps beyond the goldens, a literal re-statement of the reference BPE loop as an oracle for long
// words, and bad input.
#include <algorithm>
#include <array>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <zlib.h>

#include "core/error.h"
#include "core/utf8.h"
#include "diffusion/safetensors.h"
#include "diffusion/tokenizer.h"
#include "support/test_support.h"

namespace a3d::diffusion {
namespace {

using Ids = std::vector<int64_t>;

const Tokenizer& clip() {
  static const Tokenizer tokenizer =
      Tokenizer::load(test::shared_path("models/bpe_simple_vocab_16e6.txt.gz"));
  return tokenizer;
}

nlohmann::json golden_rows() {
  std::ifstream in(test::shared_path("goldens/common/tokenizer.json"));
  nlohmann::json doc;
  in >> doc;
  return doc.at("rows");
}

ErrorCode error_code_of(const std::function<void()>& f, std::string* message = nullptr) {
  try {
    f();
  } catch (const Error& e) {
    if (message) *message = e.what();
    return e.code();
  }
  ADD_FAILURE() << "expected an a3d::Error";
  return ErrorCode::kInternal;
}

// --- parity with the reference -------------------------------------------------------------

TEST(TokenizerGolden, VocabularyHasTheClipSize) { EXPECT_EQ(clip().vocab_size(), 49408u); }

TEST(TokenizerGolden, EveryJsonPromptMatchesBpeAndFinalIds) {
  const auto rows = golden_rows();
  ASSERT_EQ(rows.size(), 30u);
  for (const auto& row : rows) {
    const std::string prompt = row.at("prompt");
    SCOPED_TRACE("prompt: " + prompt);
    EXPECT_EQ(Tokenizer::clean(prompt), row.at("cleaned").get<std::string>());
    EXPECT_EQ(clip().encode(prompt), row.at("bpe").get<Ids>());
    const auto ids = clip().tokenize({prompt});
    ASSERT_EQ(ids.size(), 1u);
    EXPECT_EQ(ids[0], row.at("ids").get<Ids>());
  }
}

TEST(TokenizerGolden, SafetensorsIdsMatchForAllPromptsInOneBatch) {
  const auto file = SafetensorsFile::open(test::shared_path("goldens/common/tokenizer.safetensors"));
  const auto prompts = nlohmann::json::parse(file.metadata().at("prompts")).get<std::vector<std::string>>();
  const at::Tensor expected = file.tensor("ids");
  ASSERT_EQ(expected.scalar_type(), at::kLong);
  ASSERT_EQ(expected.sizes(), (std::vector<int64_t>{30, 77}));
  const auto rows = clip().tokenize(prompts);
  ASSERT_EQ(rows.size(), prompts.size());
  const int64_t* data = expected.data_ptr<int64_t>();
  for (size_t p = 0; p < rows.size(); ++p) {
    SCOPED_TRACE("prompt " + std::to_string(p) + ": " + prompts[p]);
    EXPECT_EQ(rows[p], Ids(data + p * 77, data + (p + 1) * 77));
  }
}

Ids until_end(const Ids& row) {
  auto it = std::find(row.begin(), row.end(), Tokenizer::kEndOfText);
  return Ids(row.begin(), it == row.end() ? row.end() : it + 1);
}

TEST(TokenizerGolden, SpecTableExamples) {
  EXPECT_EQ(until_end(clip().tokenize({"an astronaut riding a horse, 3d asset"})[0]),
            (Ids{49406, 550, 18376, 6765, 320, 4558, 267, 274, 323, 13039, 49407}));
  EXPECT_EQ(until_end(clip().tokenize({"A  Photo of   2023 cats' toys!!"})[0]),
            (Ids{49406, 320, 1125, 539, 273, 271, 273, 274, 3989, 262, 7162, 748, 49407}));
  EXPECT_EQ(until_end(clip().tokenize({"ugly, blurry"})[0]), (Ids{49406, 8159, 267, 21977, 49407}));
  std::string dogs;
  for (int i = 0; i < 100; ++i) dogs += i ? " dog" : "dog";
  Ids expected(77, 1929);
  expected.front() = 49406;
  expected.back() = 49407;
  EXPECT_EQ(clip().tokenize({dogs})[0], expected);
}

// --- truncation and padding ----------------------------------------------------------------

std::string repeated_words(const std::string& word, int n) {
  std::string s;
  for (int i = 0; i < n; ++i) s += (i ? " " : "") + word;
  return s;
}

TEST(TokenizerRule, RowsAreExactlyContextLengthWithZeroPadding) {
  const auto rows = clip().tokenize({"", "a tiger", repeated_words("a", 75), repeated_words("a", 76)});
  ASSERT_EQ(rows.size(), 4u);
  for (const auto& r : rows) ASSERT_EQ(r.size(), 77u);
  EXPECT_EQ(rows[0][0], 49406);
  EXPECT_EQ(rows[0][1], 49407);
  EXPECT_TRUE(std::all_of(rows[0].begin() + 2, rows[0].end(), [](int64_t v) { return v == 0; }));
  EXPECT_EQ(rows[1][3], 49407);
  EXPECT_TRUE(std::all_of(rows[1].begin() + 4, rows[1].end(), [](int64_t v) { return v == 0; }));
  // 75 words + start + end = 77 ids: fits without cutting.
  EXPECT_EQ(rows[2][75], 320);
  EXPECT_EQ(rows[2][76], 49407);
  // 76 words: cut to 77, the last one replaced by the end id.
  EXPECT_EQ(rows[3][75], 320);
  EXPECT_EQ(rows[3][76], 49407);
  EXPECT_EQ(std::count(rows[3].begin(), rows[3].end(), 320), 75);
}

TEST(TokenizerRule, OtherContextLengths) {
  EXPECT_EQ(clip().tokenize({"a tiger is sitting"}, 4)[0], (Ids{49406, 320, 6531, 49407}));
  EXPECT_EQ(clip().tokenize({"a tiger"}, 8)[0], (Ids{49406, 320, 6531, 49407, 0, 0, 0, 0}));
  EXPECT_EQ(clip().tokenize({"a tiger"}, 1)[0], (Ids{49407}));
  EXPECT_EQ(error_code_of([] { clip().tokenize({"a"}, 0); }), ErrorCode::kInvalidArgument);
  EXPECT_TRUE(clip().tokenize({}).empty());
}

// --- the cleaning steps (ftfy subset, html.unescape, whitespace, lower-casing) --------------

void expect_same_ids(const std::string& a, const std::string& b) {
  EXPECT_EQ(clip().encode(a), clip().encode(b)) << "'" << a << "' vs '" << b << "'";
}

TEST(TokenizerCleaning, FtfyFixesBeyondTheGoldens) {
  expect_same_ids("\xEF\xAC\x83" "x", "ffix");                       // ﬃ ligature
  expect_same_ids("\xE3\x80\x80tiger\xE3\x80\x80", "tiger");         // ideographic spaces
  expect_same_ids("\xEF\xBC\xA1\xEF\xBC\x81", "a!");                 // fullwidth Ａ！
  expect_same_ids("\xC2\x93quoted\xC2\x94", "\"quoted\"");           // C1 controls read as cp1252
  expect_same_ids("\x1B[31mred\x1B[0m", "red");                      // terminal escapes
  expect_same_ids("\xEF\xBB\xBF" "a\x01" "b\x7F", "ab");             // BOM and control characters
  expect_same_ids("it\xCA\xBCs", "it's");                            // U+02BC modifier apostrophe
  expect_same_ids("caf\xC3\x83\xC2\xA9 \xE6\x97\xA5", "caf\xC3\xA9 \xE6\x97\xA5");  // mojibake in mixed text
  // Legitimate accented text is left alone (15304 = "café</w>", as in the goldens).
  EXPECT_EQ(clip().encode("Caf\xC3\xA9"), (Ids{15304}));
}

TEST(TokenizerCleaning, NfcNormalization) {
  expect_same_ids("cafe\xCC\x81", "caf\xC3\xA9");                      // e + combining acute → é
  EXPECT_EQ(clip().encode("Cafe\xCC\x81"), (Ids{15304}));                // = "café</w>"
  expect_same_ids("\xE1\x84\x80\xE1\x85\xA1\xE1\x86\xA8", "\xEA\xB0\x81");  // jamo → 각
  expect_same_ids("\xE2\x84\xAB", "\xC3\x85");                          // Å (Angstrom) → Å
  // Marks are put in canonical order before composing: both spellings give ậ.
  expect_same_ids("a\xCC\xA3\xCC\x82", "\xE1\xBA\xAD");
  expect_same_ids("a\xCC\x82\xCC\xA3", "\xE1\xBA\xAD");
  expect_same_ids("\xEF\xBD\xB6\xEF\xBE\x9E", "\xE3\x82\xAC");      // half-width ｶﾞ → ガ
  // A mark with nothing to attach to stays its own pre-token.
  EXPECT_EQ(clip().encode("\xCC\x81").size(), clip().encode("\xCC\x81 ").size());
}

std::string utf8_of_hex(const std::string& hex_code_points) {
  std::string out;
  std::istringstream in(hex_code_points);
  std::string h;
  while (in >> h) append_utf8(out, static_cast<char32_t>(std::stoul(h, nullptr, 16)));
  return out;
}

// 2000 strings of combining marks, decomposable characters and jamo with CPython's
// unicodedata.normalize("NFC", s).lower() (tools/gen_unicode_tables.py --cases).
TEST(TokenizerCleaning, NfcAndLowerMatchCPythonOnGeneratedCases) {
  std::ifstream in(test::source_dir() + "/tests/tokenizer/nfc_cases.txt");
  ASSERT_TRUE(in) << "nfc_cases.txt missing";
  std::string line;
  int cases = 0;
  while (std::getline(in, line)) {
    const size_t tab = line.find('\t');
    ASSERT_NE(tab, std::string::npos) << line;
    EXPECT_EQ(Tokenizer::clean(utf8_of_hex(line.substr(0, tab))), utf8_of_hex(line.substr(tab + 1)))
        << "code points: " << line;
    ++cases;
  }
  EXPECT_EQ(cases, 2000);
}

TEST(TokenizerCleaning, HtmlReferences) {
  expect_same_ids("&amp;amp;", "&");             // unescaped twice
  expect_same_ids("&#65;&#x42;", "ab");          // numeric, decimal and hex
  expect_same_ids("&#8220;x&#8221;", "\"x\"");   // ftfy decodes first, so the quotes are uncurled
  expect_same_ids("&ampx", "&x");                // legacy reference without semicolon
  expect_same_ids("&#128;", "\xE2\x82\xAC");     // 0x80..0x9F as Windows-1252
  expect_same_ids("&#0;", "\xEF\xBF\xBD");       // NUL becomes U+FFFD
  expect_same_ids("&#1;x", "x");                 // forbidden code points vanish
  expect_same_ids("&#99999999999999999999;", "\xEF\xBF\xBD");  // out of range
  expect_same_ids("&EACUTE;", "\xC3\xA9");       // ftfy's all-caps entity
  expect_same_ids("&nosuchentity;", "& nosuchentity;");  // unknown: kept literally
  expect_same_ids("&check;", "\xE2\x9C\x93");          // html5 names beyond HTML 4
  expect_same_ids("&bne;", "=\xE2\x83\xA5");           // a reference for two code points
  expect_same_ids("&notit;", "\xC2\xACit;");            // longest legacy prefix "&not"
  // A '<' on the line turns ftfy's unescaping off: html.unescape still decodes, later, so the
  // curly quotes it produces are not straightened.
  EXPECT_NE(clip().encode("&#8220;x&#8221; <b>"), clip().encode("\"x\" <b>"));
}

TEST(TokenizerCleaning, WhitespaceAndCase) {
  expect_same_ids(" \t A\xC2\xA0\xC2\xA0" "B \n", "a b");  // NBSP is whitespace
  expect_same_ids("\xC3\x89L\xC3\x89PHANT", "\xC3\xA9l\xC3\xa9phant");  // É → é
  expect_same_ids("\xCE\xA3\xCE\x9F\xCE\xA6\xCE\x99\xCE\x91", "\xCF\x83\xCE\xBF\xCF\x86\xCE\xB9\xCE\xB1");
  expect_same_ids("\xC4\xB0", "i\xCC\x87");  // U+0130 lower-cases to two code points
  // Final sigma: ΟΔΟΣ → οδος with ς; a sigma followed by a letter stays σ.
  expect_same_ids("\xCE\x9F\xCE\x94\xCE\x9F\xCE\xA3", "\xCE\xBF\xCE\xB4\xCE\xBF\xCF\x82");
  expect_same_ids("\xCE\xA3\xCE\x91\xCE\xA3.", "\xCF\x83\xCE\xB1\xCF\x82.");
  EXPECT_NE(clip().encode("\xCE\x9F\xCE\xA3"), clip().encode("\xCE\xBF\xCF\x83"));
}

TEST(TokenizerCleaning, WordSplitRules) {
  // Special-token strings in the text become the special ids (the reference's cache does this).
  EXPECT_EQ(clip().encode("<start_of_text>a<END_OF_TEXT>"), (Ids{49406, 320, 49407}));
  // Only at the start of a word: inside a run of punctuation they are ordinary text.
  EXPECT_NE(clip().encode("!<end_of_text>").back(), 49407);
  // Contractions split before the letters; digits one by one; other symbols run together.
  expect_same_ids("dog's", "dog 's");
  expect_same_ids("'sun", "'s un");
  expect_same_ids("x2023", "x 2 0 2 3");
  expect_same_ids("a+-b", "a +- b");
}

// --- the BPE loop against a literal restatement of the reference ---------------------------

// Reads the merges and runs the reference merge loop on UTF-8 symbol strings, exactly as
// written in the reference (tuples of strings, min over pairs, one left-to-right pass).
class ReferenceBpe {
 public:
  explicit ReferenceBpe(const std::string& path) {
    gzFile f = gzopen(path.c_str(), "rb");
    std::string data;
    std::array<char, 1 << 16> buf;
    for (int n; (n = gzread(f, buf.data(), buf.size())) > 0;) data.append(buf.data(), n);
    gzclose(f);
    std::vector<std::string> lines;
    for (size_t pos = 0; lines.size() < 48895;) {
      size_t end = data.find('\n', pos);
      lines.push_back(data.substr(pos, end - pos));
      pos = end + 1;
    }
    std::vector<std::string> vocab;
    for (int b : byte_order()) vocab.push_back(byte_char(b));
    for (int b : byte_order()) vocab.push_back(byte_char(b) + "</w>");
    for (size_t r = 1; r < lines.size(); ++r) {
      const size_t sp = lines[r].find(' ');
      ranks_[{lines[r].substr(0, sp), lines[r].substr(sp + 1)}] = static_cast<int>(r - 1);
      vocab.push_back(lines[r].substr(0, sp) + lines[r].substr(sp + 1));
    }
    for (size_t i = 0; i < vocab.size(); ++i) encoder_[vocab[i]] = static_cast<int64_t>(i);
  }

  Ids encode_word(const std::string& utf8) const {
    std::vector<std::string> word;
    for (size_t i = 0; i < utf8.size(); ++i)
      word.push_back(byte_char(static_cast<unsigned char>(utf8[i])) + (i + 1 == utf8.size() ? "</w>" : ""));
    while (word.size() > 1) {
      const std::pair<std::string, std::string>* best = nullptr;
      int best_rank = 0;
      std::vector<std::pair<std::string, std::string>> pairs;
      for (size_t i = 0; i + 1 < word.size(); ++i) pairs.emplace_back(word[i], word[i + 1]);
      for (const auto& p : pairs) {
        auto it = ranks_.find(p);
        if (it != ranks_.end() && (!best || it->second < best_rank)) best = &p, best_rank = it->second;
      }
      if (!best) break;
      std::vector<std::string> merged;
      for (size_t i = 0; i < word.size();) {
        if (i + 1 < word.size() && word[i] == best->first && word[i + 1] == best->second) {
          merged.push_back(word[i] + word[i + 1]);
          i += 2;
        } else {
          merged.push_back(word[i++]);
        }
      }
      word = merged;
    }
    Ids ids;
    for (const auto& s : word) ids.push_back(encoder_.at(s));
    return ids;
  }

 private:
  static bool printable(int b) { return (b >= 33 && b <= 126) || (b >= 161 && b <= 172) || (b >= 174); }
  static std::vector<int> byte_order() {
    std::vector<int> order;
    for (int b = 0; b < 256; ++b)
      if (printable(b)) order.push_back(b);
    for (int b = 0; b < 256; ++b)
      if (!printable(b)) order.push_back(b);
    return order;
  }
  static std::string byte_char(int b) {
    int cp = b;
    if (!printable(b)) {
      cp = 256;
      for (int x = 0; x < b; ++x) cp += !printable(x);
    }
    std::string s;
    if (cp < 0x80) {
      s.push_back(static_cast<char>(cp));
    } else {
      s.push_back(static_cast<char>(0xC0 | (cp >> 6)));
      s.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
    }
    return s;
  }
  std::map<std::pair<std::string, std::string>, int> ranks_;
  std::map<std::string, int64_t> encoder_;
};

TEST(TokenizerBpe, LongRandomWordsMatchTheLiteralReferenceLoop) {
  const ReferenceBpe reference(test::shared_path("models/bpe_simple_vocab_16e6.txt.gz"));
  std::mt19937 rng(7);
  // Lower-case letters need no cleaning and form one pre-token, so encode() is pure BPE.
  const std::vector<std::string> alphabets[] = {
      {"a", "b", "e", "i", "n", "o", "r", "s", "t"},
      {"a", "b", "c", "d", "e", "f", "g", "h", "i", "j", "k", "l", "m", "n", "o", "p", "q", "r",
       "s", "t", "u", "v", "w", "x", "y", "z"},
      {"a", "\xD0\xB0", "\xD0\xBE", "\xD1\x82", "\xCE\xB1", "\xC3\xA9", "\xE6\x97\xA5"},
      {"a"}};
  for (const auto& alphabet : alphabets) {
    for (int length : {1, 2, 5, 17, 60, 300}) {
      std::string word;
      for (int i = 0; i < length; ++i) word += alphabet[rng() % alphabet.size()];
      SCOPED_TRACE("word: " + word);
      EXPECT_EQ(clip().encode(word), reference.encode_word(word));
    }
  }
}

// --- bad input and limits ------------------------------------------------------------------

TEST(TokenizerInput, InvalidUtf8IsRejectedWithItsOffset) {
  const std::string bad[] = {"a\x80" "b", "ab\xC3", "\xC0\x80", "\xED\xA0\x80", "\xF5\x80\x80\x80",
                             "\xE2\x82", "\xF0\x9F\x90"};
  for (const auto& s : bad) {
    std::string message;
    EXPECT_EQ(error_code_of([&] { clip().encode(s); }, &message), ErrorCode::kInvalidArgument);
    EXPECT_NE(message.find("not valid UTF-8"), std::string::npos) << message;
  }
  std::string message;
  EXPECT_EQ(error_code_of([&] { clip().tokenize({"fine", "a\xFF"}); }, &message),
            ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("prompt 1"), std::string::npos) << message;
}

TEST(TokenizerInput, HugePromptsAreBoundedOrRejected) {
  // Under the limit: a very long prompt is tokenized (and cut to 77 ids).
  const std::string long_prompt = repeated_words("tiger", 100000);
  EXPECT_EQ(clip().encode(long_prompt).size(), 100000u);
  const auto row = clip().tokenize({long_prompt})[0];
  EXPECT_EQ(row.size(), 77u);
  EXPECT_EQ(row[76], 49407);
  EXPECT_EQ(row[75], 6531);
  // One enormous word stays fast (the merge loop is not quadratic).
  std::mt19937 rng(3);
  std::string word;
  for (int i = 0; i < 200000; ++i) word.push_back(static_cast<char>('a' + rng() % 26));
  EXPECT_GT(clip().encode(word).size(), 50000u);
  // Over the limit: a clear error.
  std::string message;
  EXPECT_EQ(error_code_of([&] { clip().encode(std::string(Tokenizer::kMaxTextBytes + 1, 'a')); }, &message),
            ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("exceeds the tokenizer limit"), std::string::npos) << message;
}

TEST(TokenizerInput, VocabularyFileProblemsAreNamed) {
  std::string message;
  EXPECT_EQ(error_code_of([] { Tokenizer::load("/nonexistent/bpe_simple_vocab_16e6.txt.gz"); }, &message),
            ErrorCode::kNotFound);
  EXPECT_NE(message.find("/nonexistent/bpe_simple_vocab_16e6.txt.gz"), std::string::npos);

  const std::string dir = test::temp_dir("tokenizer");
  auto write_gz = [&](const std::string& name, const std::string& text) {
    const std::string path = dir + "/" + name;
    gzFile f = gzopen(path.c_str(), "wb");
    gzwrite(f, text.data(), static_cast<unsigned>(text.size()));
    gzclose(f);
    return path;
  };
  const std::string short_file = write_gz("short.txt.gz", "#version: 0.2\ni n\nt h\n");
  EXPECT_EQ(error_code_of([&] { Tokenizer::load(short_file); }, &message), ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("merges"), std::string::npos) << message;

  std::string malformed = "#version: 0.2\n";
  for (int i = 0; i < 48894; ++i) malformed += i == 10 ? "oops\n" : "i n\n";
  EXPECT_EQ(error_code_of([&] { Tokenizer::load(write_gz("malformed.txt.gz", malformed)); }, &message),
            ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("line 12"), std::string::npos) << message;

  // Not gzip at all: zlib reads plain files transparently, so this is a too-short vocabulary.
  const std::string plain = dir + "/plain.txt.gz";
  std::ofstream(plain) << "not a vocabulary";
  EXPECT_EQ(error_code_of([&] { Tokenizer::load(plain); }), ErrorCode::kInvalidArgument);
}

// --- sharing -------------------------------------------------------------------------------

TEST(TokenizerSharing, CopiesAndThreadsAgree) {
  const Tokenizer copy = clip();
  const std::vector<std::string> prompts = {"A tiger is sitting", "Caf\xC3\xA9 cr\xC3\xA8me", ""};
  const auto expected = clip().tokenize(prompts);
  EXPECT_EQ(copy.tokenize(prompts), expected);
  std::vector<std::vector<Ids>> results(4);
  std::vector<std::thread> threads;
  for (int i = 0; i < 4; ++i)
    threads.emplace_back([&, i] {
      for (int k = 0; k < 20; ++k) results[i] = copy.tokenize(prompts);
    });
  for (auto& t : threads) t.join();
  for (const auto& r : results) EXPECT_EQ(r, expected);
}

}  // namespace
}  // namespace a3d::diffusion
