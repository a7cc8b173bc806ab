// SHA-256 as lower-case hex, through OpenSSL's libcrypto: the one digest that keys the renderer's
// geometry cache (an asset's content hash), the server's asset store, job request digests and
// stored results, so a digest computed in one place always matches one computed in another.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <string_view>

namespace a3d {

// Incremental digest for data that arrives in pieces (a chunked upload).
class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void update(const void* data, size_t size);
  // The digest of everything updated so far; the object is spent afterwards.
  std::string hex_digest();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

std::string sha256_hex(std::string_view bytes);
std::string sha256_hex(std::span<const uint8_t> bytes);
// 64 lower-case hex digits: the only spelling of a digest this project writes or accepts.
bool is_sha256_hex(std::string_view text);

}  // namespace a3d
