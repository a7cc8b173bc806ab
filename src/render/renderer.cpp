#include "render/renderer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <atomic>
#include <functional>
#include <limits>
#include <mutex>
#include <string_view>
#include <thread>

#include <malloc.h>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "render/gpu_layout.h"
#include "render/gpu_mesh.h"
#include "render/host_resolve.h"
#include "render/triangle_cull.h"
#include "render/shaders.h"
#include "render/vulkan_device.h"

namespace a3d::render {

bool ViewImages::surface_point(int x, int y, asset::SurfacePoint* out) const {
  if (triangle.empty() || x < 0 || y < 0 || x >= triangle.cols || y >= triangle.rows) return false;
  const int t = triangle.at<int32_t>(y, x);
  if (t < 0) return false;
  const cv::Vec2f b = barycentric.empty() ? cv::Vec2f(0, 0) : barycentric.at<cv::Vec2f>(y, x);
  *out = {static_cast<uint32_t>(t), b[0], b[1]};
  return true;
}

namespace {

// Descriptor bindings 1..2 of the skinning pass: joints (uniform), skinned vertices. (0 was the
// bind-space vertices, which now arrive as vertex attributes.)
constexpr uint32_t kFirstBinding = 1, kBindings = 3;
constexpr uint32_t kJointBinding = 1;
constexpr size_t kMaxJoints = 1024;  // skin.vert's uniform array
constexpr uint32_t kPushBytes = 64;
constexpr VkShaderStageFlags kAllStages = VK_SHADER_STAGE_ALL;

// Where the views of one batch sit in the atlas the visibility pass draws into.
struct AtlasLayout {
  int cols = 1, rows = 1;
  int views_per_batch = 1;
};

AtlasLayout atlas_layout(int views, int w, int h, int max_w, int max_h) {
  const int cols_max = std::max(1, max_w / w), rows_max = std::max(1, max_h / h);
  AtlasLayout a;
  a.views_per_batch = std::min(views, cols_max * rows_max);
  a.rows = std::max(1, static_cast<int>(std::floor(std::sqrt(static_cast<double>(a.views_per_batch)))));
  a.rows = std::min(a.rows, rows_max);
  a.cols = (a.views_per_batch + a.rows - 1) / a.rows;
  if (a.cols > cols_max) {
    a.cols = cols_max;
    a.rows = (a.views_per_batch + a.cols - 1) / a.cols;
  }
  return a;
}

void validate_cameras(const std::vector<Camera>& cameras, int max_views, int max_size) {
  if (cameras.empty()) invalid_argument("render: no views requested");
  if (static_cast<int>(cameras.size()) > max_views)
    invalid_argument("render: {} views requested, the limit is {}", cameras.size(), max_views);
  const int w = cameras[0].width, h = cameras[0].height;
  for (size_t i = 0; i < cameras.size(); ++i) {
    const Camera& c = cameras[i];
    if (c.width <= 0 || c.height <= 0 || c.width > max_size || c.height > max_size)
      invalid_argument("render: view {} has image size {}x{}, allowed 1..{}", i, c.width, c.height, max_size);
    if (c.width != w || c.height != h)
      invalid_argument("render: view {} is {}x{} but view 0 is {}x{}; all views of a request share one size",
                       i, c.width, c.height, w, h);
    if (!c.world_to_camera.allFinite()) invalid_argument("render: view {} has a non-finite camera matrix", i);
    if (std::abs(c.world_to_camera.topLeftCorner<3, 3>().determinant()) < 1e-12f)
      invalid_argument("render: view {} has a singular camera rotation", i);
    if (!std::isfinite(c.fov_y_deg) || c.fov_y_deg <= 0.0f || c.fov_y_deg >= 180.0f)
      invalid_argument("render: view {} has field of view {} (must be within (0, 180) degrees)", i, c.fov_y_deg);
    if (!std::isfinite(c.near_plane) || !std::isfinite(c.far_plane) || c.near_plane <= 0.0f ||
        c.far_plane <= c.near_plane)
      invalid_argument("render: view {} has clip planes near {} far {} (need 0 < near < far)", i,
                       c.near_plane, c.far_plane);
  }
}

// tan of half the field of view across (x) and down (y), the lens of the host stages.
Eigen::Vector2f half_fov_tangents(const Camera& c) {
  const double t = c.tan_half_fov();
  return {static_cast<float>(t * c.width / c.height), static_cast<float>(t)};
}

// The more precise depth-only format the device can render to (Vulkan guarantees one of them).
VkFormat pick_depth_format(const VulkanDevice& device) {
  for (VkFormat f : {VK_FORMAT_D32_SFLOAT, VK_FORMAT_X8_D24_UNORM_PACK32})
    if (device.supports_depth_attachment(f)) return f;
  fail(ErrorCode::kUnavailable, "Vulkan device '{}' has no usable depth format", device.properties().deviceName);
}

class VulkanRenderer final : public Renderer {
 public:
  explicit VulkanRenderer(const RendererConfig& config);
  ~VulkanRenderer() override;

  RendererInfo info() const override;
  std::vector<ViewImages> render(const asset::Asset& asset, const asset::Pose& pose, const Framing& framing,
                                 const std::vector<Camera>& cameras, const RenderOptions& options) override;
  std::vector<ViewImages> render_skinned(const asset::Asset& asset, const asset::Matrices& skinning,
                                         const Framing& framing, const std::vector<Camera>& cameras,
                                         const RenderOptions& options) override;
  size_t cached_meshes() const override {
    std::lock_guard lock(mu_);
    return cache_.size();
  }
  RenderStats last_stats() const override {
    std::lock_guard lock(mu_);
    return stats_;
  }
  size_t cached_bytes() const override {
    std::lock_guard lock(mu_);
    return cache_.bytes();
  }

 private:
  void create_layouts();
  void create_pipelines();
  VkPipeline create_skin_pipeline();
  void ensure_buffer(Buffer& b, VkDeviceSize size, VkBufferUsageFlags usage);
  void ensure_atlas(int width, int height);
  void update_descriptors();
  struct Draw {
    uint32_t first_vertex = 0, vertex_count = 0;  // in cull_vertices_, 3 per kept triangle
  };
  void begin_commands();
  void submit_and_wait();
  void record_skin(const GpuMesh& mesh, const Framing& framing);
  void record_visibility(int views, int width, int height, const AtlasLayout& atlas, const std::vector<Draw>& draws);

  RendererConfig config_;
  VulkanDevice dev_;
  int max_size_ = 0;
  int small_centres_ = 0;  // RendererConfig::host_small_triangle_centres resolved for the device
  VkFormat depth_format_ = VK_FORMAT_D32_SFLOAT;
  VkDescriptorSetLayout set_layout_ = VK_NULL_HANDLE;
  VkPipelineLayout pipeline_layout_ = VK_NULL_HANDLE;
  VkDescriptorPool pool_ = VK_NULL_HANDLE;
  VkDescriptorSet set_ = VK_NULL_HANDLE;
  VkRenderPass render_pass_ = VK_NULL_HANDLE, skin_pass_ = VK_NULL_HANDLE;
  VkFramebuffer skin_framebuffer_ = VK_NULL_HANDLE;
  VkPipeline skin_ = VK_NULL_HANDLE, visibility_ = VK_NULL_HANDLE;
  VkCommandPool command_pool_ = VK_NULL_HANDLE;
  VkCommandBuffer cmd_ = VK_NULL_HANDLE;
  VkFence fence_ = VK_NULL_HANDLE;

  // Per-call scratch, grown on demand and reused.
  Buffer joints_, skinned_, ids_host_, cull_vertices_;
  std::vector<CullScratch> cull_scratch_;                        // per thread
  std::vector<KeptTriangles> kept_;                                // per view
  std::vector<double> part_volumes_;                               // per closed part
  std::vector<int8_t> triangle_winding_;                           // per triangle, this pose
  std::vector<std::vector<uint32_t>> small_ids_;                   // per view (SmallTriangleTarget)
  std::vector<std::vector<float>> small_depth_;                    // per view
  Image ids_, depth_;
  VkFramebuffer framebuffer_ = VK_NULL_HANDLE;

  VkQueryPool timestamps_ = VK_NULL_HANDLE;  // null when the queue has no timestamps
  uint32_t timestamp_count_ = 0;
  RenderStats stats_;

  mutable std::mutex mu_;
  MeshCache cache_;
};

VulkanRenderer::VulkanRenderer(const RendererConfig& config)
    : config_(config), dev_(config.device), cache_(dev_, config.mesh_cache_bytes) {
  const VkPhysicalDeviceLimits& lim = dev_.properties().limits;
  max_size_ = std::min<int>({config.max_image_size, static_cast<int>(lim.maxFramebufferWidth),
                             static_cast<int>(lim.maxFramebufferHeight), static_cast<int>(lim.maxImageDimension2D)});
  if (max_size_ < 1) invalid_argument("render: max_image_size {} must be positive", config.max_image_size);
  if (lim.maxUniformBufferRange < kMaxJoints * 64)
    fail(ErrorCode::kUnavailable, "Vulkan device '{}' allows uniform buffers of {} bytes, the joint palette needs {}",
         dev_.properties().deviceName, lim.maxUniformBufferRange, kMaxJoints * 64);
  depth_format_ = pick_depth_format(dev_);
  // Auto: the host takes small triangles on lavapipe, whose coverage rule it reproduces (8
  // sub-pixel bits, triangle_cull.h); any other device draws everything itself.
  const bool lavapipe_rule = std::string_view(dev_.properties().deviceName).find("llvmpipe") != std::string_view::npos &&
                             lim.subPixelPrecisionBits == 8;
  small_centres_ = config.host_small_triangle_centres >= 0 ? config.host_small_triangle_centres
                   : dev_.properties().deviceType == VK_PHYSICAL_DEVICE_TYPE_CPU && lavapipe_rule ? 16 : 0;
  if (small_centres_ > 0 && !lavapipe_rule)
    spdlog::warn("render: the host rasterises triangles of <= {} pixel centres with lavapipe's rule, but '{}' "
                 "({} sub-pixel bits) may snap differently: a few edge pixels can differ from its own render",
                 small_centres_, dev_.properties().deviceName, lim.subPixelPrecisionBits);
  create_layouts();
  create_pipelines();
  VkCommandPoolCreateInfo pinfo{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
  pinfo.flags = VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT;
  pinfo.queueFamilyIndex = dev_.queue_family();
  vk_check(vkCreateCommandPool(dev_.device(), &pinfo, nullptr, &command_pool_), "vkCreateCommandPool");
  VkCommandBufferAllocateInfo cinfo{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
  cinfo.commandPool = command_pool_;
  cinfo.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
  cinfo.commandBufferCount = 1;
  vk_check(vkAllocateCommandBuffers(dev_.device(), &cinfo, &cmd_), "vkAllocateCommandBuffers");
  if (lim.timestampComputeAndGraphics) {
    timestamp_count_ = 1 + 2 * static_cast<uint32_t>(std::max(1, config.max_views));
    VkQueryPoolCreateInfo qinfo{VK_STRUCTURE_TYPE_QUERY_POOL_CREATE_INFO};
    qinfo.queryType = VK_QUERY_TYPE_TIMESTAMP;
    qinfo.queryCount = timestamp_count_;
    vk_check(vkCreateQueryPool(dev_.device(), &qinfo, nullptr, &timestamps_), "vkCreateQueryPool");
  }
  VkFenceCreateInfo finfo{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
  vk_check(vkCreateFence(dev_.device(), &finfo, nullptr, &fence_), "vkCreateFence");
}

VulkanRenderer::~VulkanRenderer() {
  VkDevice d = dev_.device();
  vkDeviceWaitIdle(d);
  if (framebuffer_) vkDestroyFramebuffer(d, framebuffer_, nullptr);
  vkDestroyFence(d, fence_, nullptr);
  if (timestamps_) vkDestroyQueryPool(d, timestamps_, nullptr);
  vkDestroyCommandPool(d, command_pool_, nullptr);
  for (VkPipeline p : {skin_, visibility_})
    if (p) vkDestroyPipeline(d, p, nullptr);
  vkDestroyFramebuffer(d, skin_framebuffer_, nullptr);
  vkDestroyRenderPass(d, skin_pass_, nullptr);
  vkDestroyRenderPass(d, render_pass_, nullptr);
  vkDestroyDescriptorPool(d, pool_, nullptr);
  vkDestroyPipelineLayout(d, pipeline_layout_, nullptr);
  vkDestroyDescriptorSetLayout(d, set_layout_, nullptr);
}

RendererInfo VulkanRenderer::info() const {
  RendererInfo i;
  i.device_name = dev_.properties().deviceName;
  i.driver = dev_.driver_info();
  i.is_cpu = dev_.properties().deviceType == VK_PHYSICAL_DEVICE_TYPE_CPU;
  i.max_image_size = max_size_;
  i.max_views = config_.max_views;
  return i;
}

void VulkanRenderer::create_layouts() {
  VkDevice d = dev_.device();
  VkDescriptorSetLayoutBinding b[kBindings];
  for (uint32_t i = kFirstBinding; i < kBindings; ++i) {
    b[i] = {};
    b[i].binding = i;
    b[i].descriptorType = i == kJointBinding ? VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER : VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
    b[i].descriptorCount = 1;
    b[i].stageFlags = VK_SHADER_STAGE_VERTEX_BIT;
  }
  VkDescriptorSetLayoutCreateInfo linfo{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO};
  linfo.bindingCount = kBindings - kFirstBinding;
  linfo.pBindings = b + kFirstBinding;
  vk_check(vkCreateDescriptorSetLayout(d, &linfo, nullptr, &set_layout_), "vkCreateDescriptorSetLayout");
  VkPushConstantRange range{kAllStages, 0, kPushBytes};
  VkPipelineLayoutCreateInfo pl{VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO};
  pl.setLayoutCount = 1;
  pl.pSetLayouts = &set_layout_;
  pl.pushConstantRangeCount = 1;
  pl.pPushConstantRanges = &range;
  vk_check(vkCreatePipelineLayout(d, &pl, nullptr, &pipeline_layout_), "vkCreatePipelineLayout");
  VkDescriptorPoolSize sizes[2] = {{VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, kBindings - 1},
                                   {VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER, 1}};
  VkDescriptorPoolCreateInfo pinfo{VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO};
  pinfo.maxSets = 1;
  pinfo.poolSizeCount = 2;
  pinfo.pPoolSizes = sizes;
  vk_check(vkCreateDescriptorPool(d, &pinfo, nullptr, &pool_), "vkCreateDescriptorPool");
  VkDescriptorSetAllocateInfo ainfo{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO};
  ainfo.descriptorPool = pool_;
  ainfo.descriptorSetCount = 1;
  ainfo.pSetLayouts = &set_layout_;
  vk_check(vkAllocateDescriptorSets(d, &ainfo, &set_), "vkAllocateDescriptorSets");

  // Visibility pass: triangle id (R32_UINT, copied to the host) + depth (discarded).
  VkAttachmentDescription att[2] = {};
  att[0].format = VK_FORMAT_R32_UINT;
  att[0].samples = VK_SAMPLE_COUNT_1_BIT;
  att[0].loadOp = VK_ATTACHMENT_LOAD_OP_CLEAR;
  att[0].storeOp = VK_ATTACHMENT_STORE_OP_STORE;
  att[0].stencilLoadOp = VK_ATTACHMENT_LOAD_OP_DONT_CARE;
  att[0].stencilStoreOp = VK_ATTACHMENT_STORE_OP_DONT_CARE;
  att[0].initialLayout = VK_IMAGE_LAYOUT_UNDEFINED;
  att[0].finalLayout = VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL;
  att[1] = att[0];
  att[1].format = depth_format_;
  att[1].storeOp = VK_ATTACHMENT_STORE_OP_DONT_CARE;
  att[1].finalLayout = VK_IMAGE_LAYOUT_DEPTH_STENCIL_ATTACHMENT_OPTIMAL;
  VkAttachmentReference color_ref{0, VK_IMAGE_LAYOUT_COLOR_ATTACHMENT_OPTIMAL};
  VkAttachmentReference depth_ref{1, VK_IMAGE_LAYOUT_DEPTH_STENCIL_ATTACHMENT_OPTIMAL};
  VkSubpassDescription sub{};
  sub.pipelineBindPoint = VK_PIPELINE_BIND_POINT_GRAPHICS;
  sub.colorAttachmentCount = 1;
  sub.pColorAttachments = &color_ref;
  sub.pDepthStencilAttachment = &depth_ref;
  VkSubpassDependency deps[2] = {};
  deps[0].srcSubpass = VK_SUBPASS_EXTERNAL;
  deps[0].dstSubpass = 0;
  // The previous batch's copy must have read the id image before this pass overwrites it.
  deps[0].srcStageMask = VK_PIPELINE_STAGE_TRANSFER_BIT;
  deps[0].dstStageMask = VK_PIPELINE_STAGE_COLOR_ATTACHMENT_OUTPUT_BIT | VK_PIPELINE_STAGE_EARLY_FRAGMENT_TESTS_BIT |
                         VK_PIPELINE_STAGE_LATE_FRAGMENT_TESTS_BIT;
  deps[0].srcAccessMask = 0;
  deps[0].dstAccessMask = VK_ACCESS_COLOR_ATTACHMENT_WRITE_BIT | VK_ACCESS_DEPTH_STENCIL_ATTACHMENT_WRITE_BIT |
                          VK_ACCESS_DEPTH_STENCIL_ATTACHMENT_READ_BIT;
  deps[1].srcSubpass = 0;
  deps[1].dstSubpass = VK_SUBPASS_EXTERNAL;
  deps[1].srcStageMask = VK_PIPELINE_STAGE_COLOR_ATTACHMENT_OUTPUT_BIT;
  deps[1].dstStageMask = VK_PIPELINE_STAGE_TRANSFER_BIT;
  deps[1].srcAccessMask = VK_ACCESS_COLOR_ATTACHMENT_WRITE_BIT;
  deps[1].dstAccessMask = VK_ACCESS_TRANSFER_READ_BIT;
  VkRenderPassCreateInfo rp{VK_STRUCTURE_TYPE_RENDER_PASS_CREATE_INFO};
  rp.attachmentCount = 2;
  rp.pAttachments = att;
  rp.subpassCount = 1;
  rp.pSubpasses = &sub;
  rp.dependencyCount = 2;
  rp.pDependencies = deps;
  vk_check(vkCreateRenderPass(d, &rp, nullptr, &render_pass_), "vkCreateRenderPass");

  // Skinning pass: no attachments (the rasteriser is discarded), its results leave as stores.
  VkSubpassDescription skin_sub{};
  skin_sub.pipelineBindPoint = VK_PIPELINE_BIND_POINT_GRAPHICS;
  VkRenderPassCreateInfo srp{VK_STRUCTURE_TYPE_RENDER_PASS_CREATE_INFO};
  srp.subpassCount = 1;
  srp.pSubpasses = &skin_sub;
  vk_check(vkCreateRenderPass(d, &srp, nullptr, &skin_pass_), "vkCreateRenderPass");
  VkFramebufferCreateInfo fb{VK_STRUCTURE_TYPE_FRAMEBUFFER_CREATE_INFO};
  fb.renderPass = skin_pass_;
  fb.width = fb.height = fb.layers = 1;
  vk_check(vkCreateFramebuffer(d, &fb, nullptr, &skin_framebuffer_), "vkCreateFramebuffer");
}

void VulkanRenderer::create_pipelines() {
  VkDevice d = dev_.device();
  const auto t0 = std::chrono::steady_clock::now();
  auto module = [&](std::span<const uint32_t> code) { return dev_.create_shader(code.data(), code.size()); };
  skin_ = create_skin_pipeline();

  VkShaderModule vs = module(spirv::visibility_vert()), fs = module(spirv::visibility_frag());
  VkPipelineShaderStageCreateInfo stages[2] = {{VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO},
                                               {VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO}};
  stages[0].stage = VK_SHADER_STAGE_VERTEX_BIT;
  stages[0].module = vs;
  stages[0].pName = "main";
  stages[1].stage = VK_SHADER_STAGE_FRAGMENT_BIT;
  stages[1].module = fs;
  stages[1].pName = "main";
  // The kept triangles' corners in clip space (triangle_cull.h DeviceVertex), 3 per triangle.
  VkVertexInputBindingDescription vbind{0, sizeof(DeviceVertex), VK_VERTEX_INPUT_RATE_VERTEX};
  VkVertexInputAttributeDescription vattr{0, 0, VK_FORMAT_R32G32B32A32_SFLOAT, 0};
  VkPipelineVertexInputStateCreateInfo vin{VK_STRUCTURE_TYPE_PIPELINE_VERTEX_INPUT_STATE_CREATE_INFO};
  vin.vertexBindingDescriptionCount = 1;
  vin.pVertexBindingDescriptions = &vbind;
  vin.vertexAttributeDescriptionCount = 1;
  vin.pVertexAttributeDescriptions = &vattr;
  VkPipelineInputAssemblyStateCreateInfo ia{VK_STRUCTURE_TYPE_PIPELINE_INPUT_ASSEMBLY_STATE_CREATE_INFO};
  ia.topology = VK_PRIMITIVE_TOPOLOGY_TRIANGLE_LIST;
  VkPipelineViewportStateCreateInfo vp{VK_STRUCTURE_TYPE_PIPELINE_VIEWPORT_STATE_CREATE_INFO};
  vp.viewportCount = 1;
  vp.scissorCount = 1;
  VkPipelineRasterizationStateCreateInfo rs{VK_STRUCTURE_TYPE_PIPELINE_RASTERIZATION_STATE_CREATE_INFO};
  rs.polygonMode = VK_POLYGON_MODE_FILL;
  rs.cullMode = VK_CULL_MODE_NONE;  // two-sided, as the reference renders
  rs.frontFace = VK_FRONT_FACE_COUNTER_CLOCKWISE;
  rs.lineWidth = 1.0f;
  VkPipelineMultisampleStateCreateInfo ms{VK_STRUCTURE_TYPE_PIPELINE_MULTISAMPLE_STATE_CREATE_INFO};
  ms.rasterizationSamples = VK_SAMPLE_COUNT_1_BIT;
  VkPipelineDepthStencilStateCreateInfo ds{VK_STRUCTURE_TYPE_PIPELINE_DEPTH_STENCIL_STATE_CREATE_INFO};
  ds.depthTestEnable = VK_TRUE;
  ds.depthWriteEnable = VK_TRUE;
  ds.depthCompareOp = VK_COMPARE_OP_LESS;
  VkPipelineColorBlendAttachmentState blend{};
  blend.colorWriteMask = VK_COLOR_COMPONENT_R_BIT;
  VkPipelineColorBlendStateCreateInfo cb{VK_STRUCTURE_TYPE_PIPELINE_COLOR_BLEND_STATE_CREATE_INFO};
  cb.attachmentCount = 1;
  cb.pAttachments = &blend;
  VkDynamicState dyn[2] = {VK_DYNAMIC_STATE_VIEWPORT, VK_DYNAMIC_STATE_SCISSOR};
  VkPipelineDynamicStateCreateInfo dy{VK_STRUCTURE_TYPE_PIPELINE_DYNAMIC_STATE_CREATE_INFO};
  dy.dynamicStateCount = 2;
  dy.pDynamicStates = dyn;
  VkGraphicsPipelineCreateInfo gp{VK_STRUCTURE_TYPE_GRAPHICS_PIPELINE_CREATE_INFO};
  gp.stageCount = 2;
  gp.pStages = stages;
  gp.pVertexInputState = &vin;
  gp.pInputAssemblyState = &ia;
  gp.pViewportState = &vp;
  gp.pRasterizationState = &rs;
  gp.pMultisampleState = &ms;
  gp.pDepthStencilState = &ds;
  gp.pColorBlendState = &cb;
  gp.pDynamicState = &dy;
  gp.layout = pipeline_layout_;
  gp.renderPass = render_pass_;
  const VkResult r = vkCreateGraphicsPipelines(d, VK_NULL_HANDLE, 1, &gp, nullptr, &visibility_);
  vkDestroyShaderModule(d, vs, nullptr);
  vkDestroyShaderModule(d, fs, nullptr);
  vk_check(r, "vkCreateGraphicsPipelines");
  spdlog::info("render: pipelines ready in {:.1f} ms",
               std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
}

// One point per vertex, bind-space attributes in, skinned vertices stored, nothing rasterised.
VkPipeline VulkanRenderer::create_skin_pipeline() {
  VkDevice d = dev_.device();
  VkShaderModule vs = dev_.create_shader(spirv::skin_vert().data(), spirv::skin_vert().size());
  VkPipelineShaderStageCreateInfo stage{VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO};
  stage.stage = VK_SHADER_STAGE_VERTEX_BIT;
  stage.module = vs;
  stage.pName = "main";
  const VkVertexInputBindingDescription bind{0, sizeof(gpu::VertexIn), VK_VERTEX_INPUT_RATE_VERTEX};
  const VkVertexInputAttributeDescription attr[5] = {
      {0, 0, VK_FORMAT_R32G32B32A32_SFLOAT, offsetof(gpu::VertexIn, position)},
      {1, 0, VK_FORMAT_R32G32B32A32_SFLOAT, offsetof(gpu::VertexIn, normal)},
      {2, 0, VK_FORMAT_R32G32B32A32_UINT, offsetof(gpu::VertexIn, joints)},
      {3, 0, VK_FORMAT_R32G32B32A32_SFLOAT, offsetof(gpu::VertexIn, weights0)},
      {4, 0, VK_FORMAT_R32G32B32A32_SFLOAT, offsetof(gpu::VertexIn, weights1)}};
  VkPipelineVertexInputStateCreateInfo vin{VK_STRUCTURE_TYPE_PIPELINE_VERTEX_INPUT_STATE_CREATE_INFO};
  vin.vertexBindingDescriptionCount = 1;
  vin.pVertexBindingDescriptions = &bind;
  vin.vertexAttributeDescriptionCount = 5;
  vin.pVertexAttributeDescriptions = attr;
  VkPipelineInputAssemblyStateCreateInfo ia{VK_STRUCTURE_TYPE_PIPELINE_INPUT_ASSEMBLY_STATE_CREATE_INFO};
  ia.topology = VK_PRIMITIVE_TOPOLOGY_POINT_LIST;
  VkPipelineRasterizationStateCreateInfo rs{VK_STRUCTURE_TYPE_PIPELINE_RASTERIZATION_STATE_CREATE_INFO};
  rs.rasterizerDiscardEnable = VK_TRUE;
  rs.polygonMode = VK_POLYGON_MODE_FILL;
  rs.lineWidth = 1.0f;
  VkGraphicsPipelineCreateInfo gp{VK_STRUCTURE_TYPE_GRAPHICS_PIPELINE_CREATE_INFO};
  gp.stageCount = 1;
  gp.pStages = &stage;
  gp.pVertexInputState = &vin;
  gp.pInputAssemblyState = &ia;
  gp.pRasterizationState = &rs;
  gp.layout = pipeline_layout_;
  gp.renderPass = skin_pass_;
  VkPipeline p = VK_NULL_HANDLE;
  const VkResult r = vkCreateGraphicsPipelines(d, VK_NULL_HANDLE, 1, &gp, nullptr, &p);
  vkDestroyShaderModule(d, vs, nullptr);
  vk_check(r, "vkCreateGraphicsPipelines (skinning)");
  return p;
}

void VulkanRenderer::ensure_buffer(Buffer& b, VkDeviceSize size, VkBufferUsageFlags usage) {
  if (b.buffer && b.size >= size) return;
  b = dev_.create_buffer(std::max<VkDeviceSize>(size, b.size + b.size / 2), usage);
}

void VulkanRenderer::ensure_atlas(int width, int height) {
  if (ids_.image && ids_.width >= width && ids_.height >= height) return;
  width = std::max(width, ids_.width);
  height = std::max(height, ids_.height);
  if (framebuffer_) vkDestroyFramebuffer(dev_.device(), framebuffer_, nullptr);
  framebuffer_ = VK_NULL_HANDLE;
  ids_ = dev_.create_image(width, height, VK_FORMAT_R32_UINT,
                           VK_IMAGE_USAGE_COLOR_ATTACHMENT_BIT | VK_IMAGE_USAGE_TRANSFER_SRC_BIT, VK_IMAGE_ASPECT_COLOR_BIT);
  depth_ = dev_.create_image(width, height, depth_format_, VK_IMAGE_USAGE_DEPTH_STENCIL_ATTACHMENT_BIT,
                             VK_IMAGE_ASPECT_DEPTH_BIT);
  VkImageView views[2] = {ids_.view, depth_.view};
  VkFramebufferCreateInfo info{VK_STRUCTURE_TYPE_FRAMEBUFFER_CREATE_INFO};
  info.renderPass = render_pass_;
  info.attachmentCount = 2;
  info.pAttachments = views;
  info.width = static_cast<uint32_t>(width);
  info.height = static_cast<uint32_t>(height);
  info.layers = 1;
  vk_check(vkCreateFramebuffer(dev_.device(), &info, nullptr, &framebuffer_), "vkCreateFramebuffer");
}

void VulkanRenderer::update_descriptors() {
  const VkBuffer buffers[kBindings] = {VK_NULL_HANDLE, joints_.buffer, skinned_.buffer};
  VkDescriptorBufferInfo binfo[kBindings];
  VkWriteDescriptorSet writes[kBindings];
  for (uint32_t i = kFirstBinding; i < kBindings; ++i) {
    binfo[i] = {buffers[i], 0, VK_WHOLE_SIZE};
    if (i == kJointBinding) binfo[i].range = kMaxJoints * 64;
    writes[i] = {VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET};
    writes[i].dstSet = set_;
    writes[i].dstBinding = i;
    writes[i].descriptorCount = 1;
    writes[i].descriptorType = i == kJointBinding ? VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER : VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
    writes[i].pBufferInfo = &binfo[i];
  }
  vkUpdateDescriptorSets(dev_.device(), kBindings - kFirstBinding, writes + kFirstBinding, 0, nullptr);
}

void VulkanRenderer::begin_commands() {
  vk_check(vkResetCommandBuffer(cmd_, 0), "vkResetCommandBuffer");
  VkCommandBufferBeginInfo begin{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
  begin.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
  vk_check(vkBeginCommandBuffer(cmd_, &begin), "vkBeginCommandBuffer");
}

void VulkanRenderer::submit_and_wait() {
  vk_check(vkEndCommandBuffer(cmd_), "vkEndCommandBuffer");
  VkSubmitInfo submit{VK_STRUCTURE_TYPE_SUBMIT_INFO};
  submit.commandBufferCount = 1;
  submit.pCommandBuffers = &cmd_;
  vk_check(vkResetFences(dev_.device(), 1, &fence_), "vkResetFences");
  vk_check(vkQueueSubmit(dev_.queue(), 1, &submit, fence_), "vkQueueSubmit");
  const VkResult waited = vkWaitForFences(dev_.device(), 1, &fence_, VK_TRUE, 600ull * 1000 * 1000 * 1000);
  if (waited == VK_TIMEOUT) fail(ErrorCode::kDeadlineExceeded, "render: the device did not finish within 600 s");
  vk_check(waited, "vkWaitForFences");
}

void VulkanRenderer::record_skin(const GpuMesh& mesh, const Framing& framing) {
  VkCommandBuffer c = cmd_;
  begin_commands();
  VkRenderPassBeginInfo rp{VK_STRUCTURE_TYPE_RENDER_PASS_BEGIN_INFO};
  rp.renderPass = skin_pass_;
  rp.framebuffer = skin_framebuffer_;
  rp.renderArea = {{0, 0}, {1, 1}};
  vkCmdBeginRenderPass(c, &rp, VK_SUBPASS_CONTENTS_INLINE);
  vkCmdBindPipeline(c, VK_PIPELINE_BIND_POINT_GRAPHICS, skin_);
  vkCmdBindDescriptorSets(c, VK_PIPELINE_BIND_POINT_GRAPHICS, pipeline_layout_, 0, 1, &set_, 0, nullptr);
  gpu::SkinPush sp{{framing.scale, framing.offset.x(), framing.offset.y(), framing.offset.z()},
                   mesh.vertex_count, mesh.influences};
  vkCmdPushConstants(c, pipeline_layout_, kAllStages, 0, sizeof sp, &sp);
  const VkDeviceSize zero = 0;
  vkCmdBindVertexBuffers(c, 0, 1, &mesh.vertices.buffer, &zero);
  vkCmdDraw(c, mesh.vertex_count, 1, 0, 0);
  vkCmdEndRenderPass(c);
  // The host culls, projects and resolves with the skinned positions.
  VkMemoryBarrier skinned{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  skinned.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT;
  skinned.dstAccessMask = VK_ACCESS_HOST_READ_BIT;
  vkCmdPipelineBarrier(c, VK_PIPELINE_STAGE_VERTEX_SHADER_BIT, VK_PIPELINE_STAGE_HOST_BIT, 0, 1, &skinned, 0, nullptr,
                       0, nullptr);
}

void VulkanRenderer::record_visibility(int n, int w, int h, const AtlasLayout& atlas, const std::vector<Draw>& draws) {
  VkCommandBuffer c = cmd_;
  begin_commands();
  uint32_t stamp = 0;
  auto timestamp = [&] {
    if (timestamps_) vkCmdWriteTimestamp(c, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT, timestamps_, stamp++);
  };
  if (timestamps_) vkCmdResetQueryPool(c, timestamps_, 0, timestamp_count_);
  timestamp();
  vkCmdBindDescriptorSets(c, VK_PIPELINE_BIND_POINT_GRAPHICS, pipeline_layout_, 0, 1, &set_, 0, nullptr);
  for (int first = 0; first < n; first += atlas.views_per_batch) {
    const int count = std::min(atlas.views_per_batch, n - first);
    // Every view of the batch into its atlas tile, one render pass.
    VkClearValue clears[2];
    clears[0].color.uint32[0] = 0;
    clears[1].depthStencil = {1.0f, 0};
    VkRenderPassBeginInfo rp{VK_STRUCTURE_TYPE_RENDER_PASS_BEGIN_INFO};
    rp.renderPass = render_pass_;
    rp.framebuffer = framebuffer_;
    rp.renderArea = {{0, 0}, {static_cast<uint32_t>(atlas.cols * w), static_cast<uint32_t>(atlas.rows * h)}};
    rp.clearValueCount = 2;
    rp.pClearValues = clears;
    vkCmdBeginRenderPass(c, &rp, VK_SUBPASS_CONTENTS_INLINE);
    vkCmdBindPipeline(c, VK_PIPELINE_BIND_POINT_GRAPHICS, visibility_);
    for (int k = 0; k < count; ++k) {
      const Draw& d = draws[first + k];
      if (d.vertex_count == 0) continue;
      const int x = (k % atlas.cols) * w, y = (k / atlas.cols) * h;
      VkViewport viewport{static_cast<float>(x), static_cast<float>(y), static_cast<float>(w), static_cast<float>(h), 0.0f, 1.0f};
      VkRect2D scissor{{x, y}, {static_cast<uint32_t>(w), static_cast<uint32_t>(h)}};
      vkCmdSetViewport(c, 0, 1, &viewport);
      vkCmdSetScissor(c, 0, 1, &scissor);
      // The view's corners start the bound vertex range (first vertex 0), so gl_PrimitiveID is
      // an index into this view's kept triangles.
      const VkDeviceSize offset = VkDeviceSize{d.first_vertex} * sizeof(DeviceVertex);
      vkCmdBindVertexBuffers(c, 0, 1, &cull_vertices_.buffer, &offset);
      vkCmdDraw(c, d.vertex_count, 1, 0, 0);
    }
    vkCmdEndRenderPass(c);
    timestamp();
    // Each tile's ids into its own plane of the host buffer (one copy command per batch).
    std::vector<VkBufferImageCopy> regions(count);
    for (int k = 0; k < count; ++k) {
      VkBufferImageCopy& r = regions[k];
      r = {};
      r.bufferOffset = static_cast<VkDeviceSize>(first + k) * w * h * 4;
      r.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
      r.imageOffset = {(k % atlas.cols) * w, (k / atlas.cols) * h, 0};
      r.imageExtent = {static_cast<uint32_t>(w), static_cast<uint32_t>(h), 1};
    }
    vkCmdCopyImageToBuffer(c, ids_.image, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, ids_host_.buffer, count, regions.data());
    timestamp();
  }
  VkMemoryBarrier host{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  host.srcAccessMask = VK_ACCESS_TRANSFER_WRITE_BIT;
  host.dstAccessMask = VK_ACCESS_HOST_READ_BIT;
  vkCmdPipelineBarrier(c, VK_PIPELINE_STAGE_TRANSFER_BIT, VK_PIPELINE_STAGE_HOST_BIT, 0, 1, &host, 0, nullptr,
                       0, nullptr);
}

std::vector<ViewImages> VulkanRenderer::render(const asset::Asset& asset, const asset::Pose& pose,
                                               const Framing& framing, const std::vector<Camera>& cameras,
                                               const RenderOptions& options) {
  asset::Matrices skinning;
  if (!asset.skeleton.joints.empty())
    skinning = asset::skinning_matrices(asset.skeleton, asset::global_transforms(asset.tree, pose));
  return render_skinned(asset, skinning, framing, cameras, options);
}

std::vector<ViewImages> VulkanRenderer::render_skinned(const asset::Asset& asset, const asset::Matrices& skinning,
                                                       const Framing& framing, const std::vector<Camera>& cameras,
                                                       const RenderOptions& options) {
  validate_cameras(cameras, config_.max_views, max_size_);
  if (!std::isfinite(framing.scale) || framing.scale <= 0.0f || !framing.offset.allFinite())
    invalid_argument("render: framing scale {} / offset must be finite with a positive scale", framing.scale);
  if (!options.background.allFinite() || !std::isfinite(options.ambient))
    invalid_argument("render: background colour and ambient must be finite");
  const bool skinned = !asset.mesh.weights.empty() && !asset.skeleton.joints.empty();
  if (skinned && skinning.size() > kMaxJoints)
    invalid_argument("render: the skeleton has {} joints, the renderer supports up to {}", skinning.size(), kMaxJoints);
  if (skinned && skinning.size() != asset.skeleton.joints.size())
    invalid_argument("render: {} skinning matrices for {} joints", skinning.size(), asset.skeleton.joints.size());
  for (size_t j = 0; j < skinning.size(); ++j)
    if (!skinning[j].allFinite()) invalid_argument("render: skinning matrix of joint {} is not finite", j);

  const int n = static_cast<int>(cameras.size());
  const int w = cameras[0].width, h = cameras[0].height;
  const VkPhysicalDeviceLimits& lim = dev_.properties().limits;
  const int max_w = std::min<int>({static_cast<int>(lim.maxFramebufferWidth), static_cast<int>(lim.maxImageDimension2D),
                                   std::max(config_.max_atlas_size, w)});
  const int max_h = std::min<int>({static_cast<int>(lim.maxFramebufferHeight), static_cast<int>(lim.maxImageDimension2D),
                                   std::max(config_.max_atlas_size, h)});
  const AtlasLayout atlas = atlas_layout(n, w, h, max_w, max_h);
  const size_t pixels = static_cast<size_t>(w) * h * n;
  if (pixels > config_.max_total_pixels)
    invalid_argument("render: {} views of {}x{} are {} pixels, the limit per request is {}", n, w, h, pixels,
                     config_.max_total_pixels);

  using Clock = std::chrono::steady_clock;
  auto ms = [](Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); };
  std::lock_guard lock(mu_);
  RenderStats stats;
  const auto t_start = Clock::now();
  bool uploaded = false;
  std::shared_ptr<GpuMesh> mesh = cache_.get(asset, &uploaded);
  const auto t0 = Clock::now();
  if (uploaded) stats.upload_ms = ms(t_start, t0);
  const VkBufferUsageFlags storage = VK_BUFFER_USAGE_STORAGE_BUFFER_BIT;
  ensure_buffer(joints_, kMaxJoints * 64, VK_BUFFER_USAGE_UNIFORM_BUFFER_BIT);
  ensure_buffer(skinned_, static_cast<VkDeviceSize>(mesh->vertex_count) * 32, storage);
  ensure_buffer(ids_host_, pixels * 4, VK_BUFFER_USAGE_TRANSFER_DST_BIT);
  ensure_atlas(atlas.cols * w, atlas.rows * h);

  auto* jm = static_cast<float*>(joints_.mapped);
  if (skinned) {
    for (size_t j = 0; j < skinning.size(); ++j) std::memcpy(jm + 16 * j, skinning[j].data(), 64);
  } else {
    const Eigen::Matrix4f identity = Eigen::Matrix4f::Identity();
    std::memcpy(jm, identity.data(), 64);
  }
  std::vector<Eigen::Vector2f> lens(n);
  for (int v = 0; v < n; ++v) lens[v] = half_fov_tangents(cameras[v]);
  update_descriptors();

  const int threads = std::min(n, resolve(config_.threads).render);
  auto parallel_views = [&](const std::function<void(int view, int thread)>& fn) {
    std::atomic<int> next{0};
    auto work = [&](int thread) {
      for (int v = next++; v < n; v = next++) fn(v, thread);
    };
    std::vector<std::thread> pool;
    for (int i = 1; i < threads; ++i) pool.emplace_back(work, i);
    work(0);
    for (auto& t : pool) t.join();
  };

  // 1. Skin once per pose on the device.
  record_skin(*mesh, framing);
  const auto t_submit = Clock::now();
  stats.prepare_ms = ms(t0, t_submit);
  submit_and_wait();
  const auto t_skinned = Clock::now();
  stats.skin_ms = ms(t_submit, t_skinned);

  // 2. Cull per view on the host, all views' survivors into one index buffer.
  cull_scratch_.resize(std::max(1, threads));
  kept_.resize(n);
  const bool small_triangles = small_centres_ > 0;
  small_ids_.resize(n);
  small_depth_.resize(n);
  const auto* skinned_host = static_cast<const float*>(skinned_.mapped);
  const auto* mesh_indices = static_cast<const uint32_t*>(mesh->indices.mapped);
  // Back faces of a closed part are never the nearest surface; the pose decides which side is out.
  if (mesh->closed.count > 0)
    part_windings(skinned_host, mesh_indices, mesh->closed, part_volumes_, triangle_winding_);
  parallel_views([&](int v, int thread) {
    CullView cv{cameras[v].world_to_camera, lens[v].x(), lens[v].y(), w, h, cameras[v].near_plane,
                cameras[v].far_plane};
    if (mesh->closed.count > 0) cv.triangle_winding = triangle_winding_.data();
    SmallTriangleTarget small;
    if (small_triangles) {
      small_ids_[v].assign(static_cast<size_t>(w) * h, 0u);
      small_depth_[v].assign(static_cast<size_t>(w) * h, std::numeric_limits<float>::infinity());
      small = {small_ids_[v].data(), small_depth_[v].data(), small_centres_};
    }
    cull_triangles(skinned_host, mesh->vertex_count, mesh_indices, mesh->triangle_count, cv, cull_scratch_[thread],
                   kept_[v], small_triangles ? &small : nullptr);
  });
  std::vector<Draw> draws(n);
  size_t total = 0;
  for (int v = 0; v < n; ++v) {
    draws[v] = {static_cast<uint32_t>(total), static_cast<uint32_t>(kept_[v].vertices().size())};
    total += kept_[v].vertices().size();
  }
  ensure_buffer(cull_vertices_, std::max<size_t>(total, 3) * sizeof(DeviceVertex), VK_BUFFER_USAGE_VERTEX_BUFFER_BIT);
  // Survivors' corners into the device-visible vertex buffer, views in parallel.
  parallel_views([&](int v, int) {
    const std::vector<DeviceVertex>& corners = kept_[v].vertices();
    if (!corners.empty())
      std::memcpy(static_cast<DeviceVertex*>(cull_vertices_.mapped) + draws[v].first_vertex, corners.data(),
                  corners.size() * sizeof(DeviceVertex));
  });
  const auto t_culled = Clock::now();
  stats.cull_ms = ms(t_skinned, t_culled);
  for (int v = 0; v < n; ++v) stats.drawn_triangles += kept_[v].size();

  // 3. Visibility of all views in one submission, ids to the host.
  record_visibility(n, w, h, atlas, draws);
  submit_and_wait();
  const auto t1 = Clock::now();
  stats.device_ms = ms(t_culled, t1);
  const int batches = (n + atlas.views_per_batch - 1) / atlas.views_per_batch;
  if (timestamps_) {
    std::vector<uint64_t> ticks(1 + 2 * batches);
    if (vkGetQueryPoolResults(dev_.device(), timestamps_, 0, static_cast<uint32_t>(ticks.size()),
                              ticks.size() * sizeof(uint64_t), ticks.data(), sizeof(uint64_t),
                              VK_QUERY_RESULT_64_BIT) == VK_SUCCESS) {
      const double period = dev_.properties().limits.timestampPeriod * 1e-6;  // ms per tick
      for (int b = 0; b < batches; ++b) {
        stats.raster_ms += (ticks[1 + 2 * b] - ticks[2 * b]) * period;
        stats.transfer_ms += (ticks[2 + 2 * b] - ticks[1 + 2 * b]) * period;
      }
    }
  }

  // Resolve on the host, views spread over the render threads.
  ResolveMesh rm;
  rm.skinned = static_cast<const float*>(skinned_.mapped);
  rm.indices = static_cast<const uint32_t*>(mesh->indices.mapped);
  rm.tri_material = static_cast<const uint32_t*>(mesh->tri_material.mapped);
  rm.shading = static_cast<const gpu::Shading*>(mesh->shading.mapped);
  rm.materials = static_cast<const gpu::MaterialData*>(mesh->materials.mapped);
  rm.texels = static_cast<const uint32_t*>(mesh->texels.mapped);
  std::vector<ViewImages> out(n);
  parallel_views([&](int v, int) {
    ResolveView rv;
    rv.ids = static_cast<const uint32_t*>(ids_host_.mapped) + static_cast<size_t>(v) * w * h;
    rv.triangle_of = kept_[v].data();
    rv.drawn = static_cast<uint32_t>(kept_[v].size());
    if (small_triangles) rv.small_ids = small_ids_[v].data();
    rv.camera_from_world = cameras[v].world_to_camera;
    rv.tan_half_x = lens[v].x();
    rv.tan_half_y = lens[v].y();
    rv.width = w;
    rv.height = h;
    resolve_view(rm, rv, options, out[v]);
  });
  stats.resolve_ms = ms(t1, Clock::now());
  stats.triangles = mesh->triangle_count;
  stats.views = static_cast<size_t>(n);
  stats_ = stats;
  spdlog::debug("render: {} views {}x{} of {} triangles ({} drawn after culling): skin {:.2f} ms, cull {:.2f} ms, "
                "visibility {:.2f} ms (raster {:.2f}, id copy {:.2f}), resolve {:.2f} ms", n, w, h, stats.triangles,
                stats.drawn_triangles, stats.skin_ms, stats.cull_ms, stats.device_ms, stats.raster_ms,
                stats.transfer_ms, stats.resolve_ms);
  return out;
}

}  // namespace

std::unique_ptr<Renderer> Renderer::create(const RendererConfig& config) {
  if (config.max_views < 1) invalid_argument("render: max_views {} must be positive", config.max_views);
  apply_render_threads(config.threads);
  if (config.tune_malloc) {
    mallopt(M_TRIM_THRESHOLD, 1 << 30);
    mallopt(M_MMAP_THRESHOLD, 32 << 20);
  }
  return std::make_unique<VulkanRenderer>(config);
}

std::vector<std::string> Renderer::list_devices() { return VulkanDevice::device_names(); }

}  // namespace a3d::render
