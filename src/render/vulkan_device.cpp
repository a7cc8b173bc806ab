#include "render/vulkan_device.h"

#include <algorithm>
#include <cctype>
#include <cstring>

#include <spdlog/spdlog.h>

#include "core/error.h"

namespace a3d::render {

void vk_check(VkResult result, const char* what) {
  if (result != VK_SUCCESS) internal_error("Vulkan: {} failed (VkResult {})", what, static_cast<int>(result));
}

Buffer& Buffer::operator=(Buffer&& o) noexcept {
  if (this != &o) {
    reset();
    std::swap(buffer, o.buffer);
    std::swap(memory, o.memory);
    std::swap(size, o.size);
    std::swap(mapped, o.mapped);
    std::swap(device, o.device);
  }
  return *this;
}

void Buffer::reset() {
  if (device == VK_NULL_HANDLE) return;
  if (mapped) vkUnmapMemory(device, memory);
  if (buffer) vkDestroyBuffer(device, buffer, nullptr);
  if (memory) vkFreeMemory(device, memory, nullptr);
  buffer = VK_NULL_HANDLE;
  memory = VK_NULL_HANDLE;
  mapped = nullptr;
  size = 0;
  device = VK_NULL_HANDLE;
}

Image& Image::operator=(Image&& o) noexcept {
  if (this != &o) {
    reset();
    std::swap(image, o.image);
    std::swap(memory, o.memory);
    std::swap(view, o.view);
    std::swap(device, o.device);
    std::swap(width, o.width);
    std::swap(height, o.height);
  }
  return *this;
}

void Image::reset() {
  if (device == VK_NULL_HANDLE) return;
  if (view) vkDestroyImageView(device, view, nullptr);
  if (image) vkDestroyImage(device, image, nullptr);
  if (memory) vkFreeMemory(device, memory, nullptr);
  image = VK_NULL_HANDLE;
  memory = VK_NULL_HANDLE;
  view = VK_NULL_HANDLE;
  device = VK_NULL_HANDLE;
  width = height = 0;
}

namespace {

VkInstance make_instance() {
  VkApplicationInfo app{VK_STRUCTURE_TYPE_APPLICATION_INFO};
  app.pApplicationName = "articulate3d";
  app.apiVersion = VK_API_VERSION_1_1;
  VkInstanceCreateInfo info{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
  info.pApplicationInfo = &app;
  VkInstance instance = VK_NULL_HANDLE;
  const VkResult r = vkCreateInstance(&info, nullptr, &instance);
  if (r != VK_SUCCESS)
    fail(ErrorCode::kUnavailable,
         "no Vulkan: vkCreateInstance failed (VkResult {}); install a Vulkan driver such as Mesa "
         "lavapipe (mesa-vulkan-drivers)",
         static_cast<int>(r));
  return instance;
}

std::vector<VkPhysicalDevice> physical_devices(VkInstance instance) {
  uint32_t n = 0;
  vkEnumeratePhysicalDevices(instance, &n, nullptr);
  std::vector<VkPhysicalDevice> out(n);
  if (n) vkEnumeratePhysicalDevices(instance, &n, out.data());
  out.resize(n);
  return out;
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

}  // namespace

std::vector<std::string> VulkanDevice::device_names() {
  VkApplicationInfo app{VK_STRUCTURE_TYPE_APPLICATION_INFO};
  app.apiVersion = VK_API_VERSION_1_1;
  VkInstanceCreateInfo info{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
  info.pApplicationInfo = &app;
  VkInstance instance = VK_NULL_HANDLE;
  if (vkCreateInstance(&info, nullptr, &instance) != VK_SUCCESS) return {};
  std::vector<std::string> names;
  for (VkPhysicalDevice d : physical_devices(instance)) {
    VkPhysicalDeviceProperties p;
    vkGetPhysicalDeviceProperties(d, &p);
    names.emplace_back(p.deviceName);
  }
  vkDestroyInstance(instance, nullptr);
  return names;
}

VulkanDevice::VulkanDevice(const std::string& selector) {
  instance_ = make_instance();
  try {
    const std::vector<VkPhysicalDevice> devices = physical_devices(instance_);
    if (devices.empty())
      fail(ErrorCode::kUnavailable, "no Vulkan device found (is mesa-vulkan-drivers installed?)");
    std::vector<VkPhysicalDeviceProperties> props(devices.size());
    std::string present;
    for (size_t i = 0; i < devices.size(); ++i) {
      vkGetPhysicalDeviceProperties(devices[i], &props[i]);
      present += fmt::format("{}[{}] {}", i ? ", " : "", i, props[i].deviceName);
    }
    int chosen = -1;
    if (selector.empty()) {
      for (size_t i = 0; i < devices.size() && chosen < 0; ++i)
        if (props[i].deviceType == VK_PHYSICAL_DEVICE_TYPE_CPU) chosen = static_cast<int>(i);
      if (chosen < 0) chosen = 0;
    } else if (std::all_of(selector.begin(), selector.end(), ::isdigit)) {
      const long index = std::strtol(selector.c_str(), nullptr, 10);
      if (index >= 0 && index < static_cast<long>(devices.size())) chosen = static_cast<int>(index);
    } else {
      for (size_t i = 0; i < devices.size() && chosen < 0; ++i)
        if (lower(props[i].deviceName).find(lower(selector)) != std::string::npos)
          chosen = static_cast<int>(i);
    }
    if (chosen < 0)
      invalid_argument("Vulkan device '{}' not found; devices present: {}", selector, present);
    physical_ = devices[chosen];
    properties_ = props[chosen];
    if (VK_API_VERSION_MAJOR(properties_.apiVersion) == 1 && VK_API_VERSION_MINOR(properties_.apiVersion) < 1)
      fail(ErrorCode::kUnavailable, "Vulkan device '{}' supports only Vulkan 1.0; 1.1 is required",
           properties_.deviceName);
    vkGetPhysicalDeviceMemoryProperties(physical_, &memory_);

    VkPhysicalDeviceDriverProperties driver{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_DRIVER_PROPERTIES};
    VkPhysicalDeviceProperties2 props2{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2};
    props2.pNext = &driver;
    vkGetPhysicalDeviceProperties2(physical_, &props2);
    driver_info_ = fmt::format("{} {}", driver.driverName, driver.driverInfo);

    VkPhysicalDeviceFeatures features{};
    vkGetPhysicalDeviceFeatures(physical_, &features);
    if (!features.geometryShader || !features.vertexPipelineStoresAndAtomics)
      fail(ErrorCode::kUnavailable,
           "Vulkan device '{}' lacks the geometryShader feature (needed for gl_PrimitiveID) or "
           "vertexPipelineStoresAndAtomics (vertex-shader skinning)",
           properties_.deviceName);

    uint32_t nq = 0;
    vkGetPhysicalDeviceQueueFamilyProperties(physical_, &nq, nullptr);
    std::vector<VkQueueFamilyProperties> families(nq);
    vkGetPhysicalDeviceQueueFamilyProperties(physical_, &nq, families.data());
    bool found = false;
    for (uint32_t i = 0; i < nq && !found; ++i) {
      const VkQueueFlags need = VK_QUEUE_GRAPHICS_BIT | VK_QUEUE_COMPUTE_BIT;
      if ((families[i].queueFlags & need) == need) {
        queue_family_ = i;
        found = true;
      }
    }
    if (!found)
      fail(ErrorCode::kUnavailable, "Vulkan device '{}' has no graphics+compute queue",
           properties_.deviceName);

    const float priority = 1.0f;
    VkDeviceQueueCreateInfo qinfo{VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
    qinfo.queueFamilyIndex = queue_family_;
    qinfo.queueCount = 1;
    qinfo.pQueuePriorities = &priority;
    VkPhysicalDeviceFeatures enabled{};
    enabled.geometryShader = VK_TRUE;
    enabled.vertexPipelineStoresAndAtomics = VK_TRUE;
    VkDeviceCreateInfo dinfo{VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
    dinfo.queueCreateInfoCount = 1;
    dinfo.pQueueCreateInfos = &qinfo;
    dinfo.pEnabledFeatures = &enabled;
    vk_check(vkCreateDevice(physical_, &dinfo, nullptr, &device_), "vkCreateDevice");
    vkGetDeviceQueue(device_, queue_family_, 0, &queue_);
    spdlog::info("render: Vulkan device '{}' ({}), devices present: {}", properties_.deviceName,
                 driver_info_, present);
  } catch (...) {
    if (device_) vkDestroyDevice(device_, nullptr);
    vkDestroyInstance(instance_, nullptr);
    throw;
  }
}

VulkanDevice::~VulkanDevice() {
  if (device_) {
    vkDeviceWaitIdle(device_);
    vkDestroyDevice(device_, nullptr);
  }
  if (instance_) vkDestroyInstance(instance_, nullptr);
}

uint32_t VulkanDevice::memory_type(uint32_t bits, VkMemoryPropertyFlags wanted) const {
  // Prefer a type that is also host-cached (fast CPU reads of the read-back buffer).
  for (VkMemoryPropertyFlags extra : {VkMemoryPropertyFlags(VK_MEMORY_PROPERTY_HOST_CACHED_BIT),
                                      VkMemoryPropertyFlags(0)}) {
    for (uint32_t i = 0; i < memory_.memoryTypeCount; ++i) {
      const VkMemoryPropertyFlags f = memory_.memoryTypes[i].propertyFlags;
      if ((bits & (1u << i)) && (f & (wanted | extra)) == (wanted | extra)) return i;
    }
  }
  fail(ErrorCode::kResourceExhausted, "Vulkan: no memory type with flags {:#x} for bits {:#x}", wanted, bits);
}

Buffer VulkanDevice::create_buffer(VkDeviceSize size, VkBufferUsageFlags usage) const {
  Buffer b;
  b.device = device_;
  b.size = std::max<VkDeviceSize>(size, 16);
  VkBufferCreateInfo info{VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
  info.size = b.size;
  info.usage = usage;
  info.sharingMode = VK_SHARING_MODE_EXCLUSIVE;
  vk_check(vkCreateBuffer(device_, &info, nullptr, &b.buffer), "vkCreateBuffer");
  VkMemoryRequirements req;
  vkGetBufferMemoryRequirements(device_, b.buffer, &req);
  VkMemoryAllocateInfo alloc{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
  alloc.allocationSize = req.size;
  alloc.memoryTypeIndex =
      memory_type(req.memoryTypeBits, VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT);
  const VkResult r = vkAllocateMemory(device_, &alloc, nullptr, &b.memory);
  if (r != VK_SUCCESS)
    fail(ErrorCode::kResourceExhausted, "Vulkan: cannot allocate {} bytes (VkResult {})", req.size,
         static_cast<int>(r));
  vk_check(vkBindBufferMemory(device_, b.buffer, b.memory, 0), "vkBindBufferMemory");
  vk_check(vkMapMemory(device_, b.memory, 0, VK_WHOLE_SIZE, 0, &b.mapped), "vkMapMemory");
  return b;
}

Image VulkanDevice::create_image(int width, int height, VkFormat format, VkImageUsageFlags usage,
                                 VkImageAspectFlags aspect) const {
  Image img;
  img.device = device_;
  img.width = width;
  img.height = height;
  VkImageCreateInfo info{VK_STRUCTURE_TYPE_IMAGE_CREATE_INFO};
  info.imageType = VK_IMAGE_TYPE_2D;
  info.format = format;
  info.extent = {static_cast<uint32_t>(width), static_cast<uint32_t>(height), 1};
  info.mipLevels = 1;
  info.arrayLayers = 1;
  info.samples = VK_SAMPLE_COUNT_1_BIT;
  info.tiling = VK_IMAGE_TILING_OPTIMAL;
  info.usage = usage;
  info.initialLayout = VK_IMAGE_LAYOUT_UNDEFINED;
  vk_check(vkCreateImage(device_, &info, nullptr, &img.image), "vkCreateImage");
  VkMemoryRequirements req;
  vkGetImageMemoryRequirements(device_, img.image, &req);
  VkMemoryAllocateInfo alloc{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
  alloc.allocationSize = req.size;
  alloc.memoryTypeIndex = memory_type(req.memoryTypeBits, 0);
  const VkResult r = vkAllocateMemory(device_, &alloc, nullptr, &img.memory);
  if (r != VK_SUCCESS)
    fail(ErrorCode::kResourceExhausted, "Vulkan: cannot allocate a {}x{} image (VkResult {})", width,
         height, static_cast<int>(r));
  vk_check(vkBindImageMemory(device_, img.image, img.memory, 0), "vkBindImageMemory");
  VkImageViewCreateInfo vinfo{VK_STRUCTURE_TYPE_IMAGE_VIEW_CREATE_INFO};
  vinfo.image = img.image;
  vinfo.viewType = VK_IMAGE_VIEW_TYPE_2D;
  vinfo.format = format;
  vinfo.subresourceRange = {aspect, 0, 1, 0, 1};
  vk_check(vkCreateImageView(device_, &vinfo, nullptr, &img.view), "vkCreateImageView");
  return img;
}

bool VulkanDevice::supports_depth_attachment(VkFormat format) const {
  VkFormatProperties p;
  vkGetPhysicalDeviceFormatProperties(physical_, format, &p);
  return p.optimalTilingFeatures & VK_FORMAT_FEATURE_DEPTH_STENCIL_ATTACHMENT_BIT;
}

VkShaderModule VulkanDevice::create_shader(const uint32_t* code, size_t words) const {
  VkShaderModuleCreateInfo info{VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO};
  info.codeSize = words * sizeof(uint32_t);
  info.pCode = code;
  VkShaderModule m = VK_NULL_HANDLE;
  vk_check(vkCreateShaderModule(device_, &info, nullptr, &m), "vkCreateShaderModule");
  return m;
}

}  // namespace a3d::render
