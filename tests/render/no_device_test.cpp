// Without any Vulkan driver the renderer must fail once, clearly, with kUnavailable (the server
// then reports the render capability as not serving). Its own executable: it hides the drivers
// from the Vulkan loader through the environment before any instance exists.
#include <gtest/gtest.h>

#include <cstdlib>

#include "core/error.h"
#include "render/renderer.h"
#include "support/expect_error.h"

namespace a3d {
namespace {

TEST(RendererWithoutDevice, FailsWithUnavailable) {
  setenv("VK_ICD_FILENAMES", "/nonexistent/a3d_no_such_icd.json", 1);
  setenv("VK_DRIVER_FILES", "/nonexistent/a3d_no_such_icd.json", 1);
  EXPECT_TRUE(render::Renderer::list_devices().empty());
  test::expect_error(ErrorCode::kUnavailable, "Vulkan", [] { render::Renderer::create({}); });
}

}  // namespace
}  // namespace a3d
