/* VK_LAYER_SHATTERBOX_pool_limit: descriptor pools that honour their maxSets.
 *
 * Why: Taichi 1.7 never frees a descriptor set one by one; it drops a whole pool once every set
 * allocated from it is released, and it starts a new pool only when an allocation fails. Software
 * Vulkan (lavapipe, Mesa 22.3 and 25.0) never fails one: a pool takes sets past its maxSets, so
 * Taichi keeps one pool for the whole process and every set of every kernel launch stays in it
 * (about 0.3 kB a launch on Mesa 22.3; on Mesa 25 one memory mapping a set, and past the kernel's
 * 65,530 mappings a launch segfaults). Failing an allocation beyond maxSets, as the spec allows
 * (VK_ERROR_OUT_OF_POOL_MEMORY), lets Taichi move on to a fresh pool and free the old one.
 *
 * Built and enabled by sim/vulkan_layer/__init__.py. Every other call goes straight to the driver.
 */
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <vulkan/vulkan.h>
#include <vulkan/vk_layer.h>

#define EXPORT __attribute__((visibility("default")))

typedef void *DispatchKey; /* a dispatchable handle's first word: the loader's dispatch table */
static DispatchKey key_of(const void *handle) { return *(DispatchKey *const *)handle; }

struct instance_link {
    DispatchKey key;
    VkInstance instance;
    PFN_vkGetInstanceProcAddr next_gipa;
    PFN_vkDestroyInstance next_destroy;
    struct instance_link *next;
};

struct device_link {
    DispatchKey key;
    PFN_vkGetDeviceProcAddr next_gdpa;
    PFN_vkDestroyDevice destroy_device;
    PFN_vkCreateDescriptorPool create_pool;
    PFN_vkDestroyDescriptorPool destroy_pool;
    PFN_vkResetDescriptorPool reset_pool;
    PFN_vkAllocateDescriptorSets allocate_sets;
    PFN_vkFreeDescriptorSets free_sets;
    struct device_link *next;
};

struct pool_count {
    VkDevice device;
    VkDescriptorPool pool;
    uint32_t max_sets, live_sets;
    struct pool_count *next;
};

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static struct instance_link *instances;
static struct device_link *devices;
static struct pool_count *pools;
static uint64_t refused; /* allocations failed for a full pool: how often a caller moved on */

/* For tests and diagnostics (the Python side opens this same library): pools alive, descriptor
 * sets alive in them, allocations refused so far. */
EXPORT void shatterbox_pool_limit_stats(uint64_t *pools_alive, uint64_t *sets_alive, uint64_t *refusals) {
    pthread_mutex_lock(&lock);
    uint64_t n = 0, sets = 0;
    for (struct pool_count *it = pools; it; it = it->next) {
        n++;
        sets += it->live_sets;
    }
    *pools_alive = n;
    *sets_alive = sets;
    *refusals = refused;
    pthread_mutex_unlock(&lock);
}

static struct instance_link *find_instance(DispatchKey key) {
    pthread_mutex_lock(&lock);
    struct instance_link *it = instances;
    while (it && it->key != key) it = it->next;
    pthread_mutex_unlock(&lock);
    return it;
}

static struct device_link *find_device(DispatchKey key) {
    pthread_mutex_lock(&lock);
    struct device_link *it = devices;
    while (it && it->key != key) it = it->next;
    pthread_mutex_unlock(&lock);
    return it;
}

/* with the lock held */
static struct pool_count **find_pool(VkDevice device, VkDescriptorPool pool) {
    struct pool_count **it = &pools;
    while (*it && !((*it)->device == device && (*it)->pool == pool)) it = &(*it)->next;
    return it;
}

static VKAPI_ATTR VkResult VKAPI_CALL pool_limit_CreateDescriptorPool(
    VkDevice device, const VkDescriptorPoolCreateInfo *info, const VkAllocationCallbacks *alloc,
    VkDescriptorPool *pool) {
    struct device_link *d = find_device(key_of(device));
    VkResult result = d->create_pool(device, info, alloc, pool);
    if (result != VK_SUCCESS) return result;
    struct pool_count *count = calloc(1, sizeof *count);
    if (!count) return result; /* untracked: it behaves as the driver does */
    count->device = device;
    count->pool = *pool;
    count->max_sets = info->maxSets;
    pthread_mutex_lock(&lock);
    count->next = pools;
    pools = count;
    pthread_mutex_unlock(&lock);
    return result;
}

static VKAPI_ATTR void VKAPI_CALL pool_limit_DestroyDescriptorPool(
    VkDevice device, VkDescriptorPool pool, const VkAllocationCallbacks *alloc) {
    struct device_link *d = find_device(key_of(device));
    pthread_mutex_lock(&lock);
    struct pool_count **it = find_pool(device, pool);
    if (*it) {
        struct pool_count *gone = *it;
        *it = gone->next;
        free(gone);
    }
    pthread_mutex_unlock(&lock);
    d->destroy_pool(device, pool, alloc);
}

static VKAPI_ATTR VkResult VKAPI_CALL pool_limit_ResetDescriptorPool(
    VkDevice device, VkDescriptorPool pool, VkDescriptorPoolResetFlags flags) {
    struct device_link *d = find_device(key_of(device));
    pthread_mutex_lock(&lock);
    struct pool_count *count = *find_pool(device, pool);
    if (count) count->live_sets = 0;
    pthread_mutex_unlock(&lock);
    return d->reset_pool(device, pool, flags);
}

static VKAPI_ATTR VkResult VKAPI_CALL pool_limit_AllocateDescriptorSets(
    VkDevice device, const VkDescriptorSetAllocateInfo *info, VkDescriptorSet *sets) {
    struct device_link *d = find_device(key_of(device));
    uint32_t n = info->descriptorSetCount;
    pthread_mutex_lock(&lock);
    struct pool_count *count = *find_pool(device, info->descriptorPool);
    if (count) {
        if (count->live_sets + n > count->max_sets) {
            refused++;
            pthread_mutex_unlock(&lock);
            return VK_ERROR_OUT_OF_POOL_MEMORY;
        }
        count->live_sets += n; /* reserved before the call: another thread may allocate meanwhile */
    }
    pthread_mutex_unlock(&lock);
    VkResult result = d->allocate_sets(device, info, sets);
    if (result != VK_SUCCESS && count) {
        pthread_mutex_lock(&lock);
        count = *find_pool(device, info->descriptorPool);
        if (count) count->live_sets -= n;
        pthread_mutex_unlock(&lock);
    }
    return result;
}

static VKAPI_ATTR VkResult VKAPI_CALL pool_limit_FreeDescriptorSets(
    VkDevice device, VkDescriptorPool pool, uint32_t n, const VkDescriptorSet *sets) {
    struct device_link *d = find_device(key_of(device));
    VkResult result = d->free_sets(device, pool, n, sets);
    uint32_t freed = 0;
    for (uint32_t i = 0; i < n; i++) freed += sets[i] != VK_NULL_HANDLE;
    pthread_mutex_lock(&lock);
    struct pool_count *count = *find_pool(device, pool);
    if (count) count->live_sets = count->live_sets > freed ? count->live_sets - freed : 0;
    pthread_mutex_unlock(&lock);
    return result;
}

static VKAPI_ATTR void VKAPI_CALL pool_limit_DestroyDevice(VkDevice device, const VkAllocationCallbacks *alloc) {
    DispatchKey key = key_of(device);
    pthread_mutex_lock(&lock);
    struct device_link **it = &devices;
    while (*it && (*it)->key != key) it = &(*it)->next;
    struct device_link *gone = *it;
    if (gone) *it = gone->next;
    struct pool_count **p = &pools;
    while (*p) {
        if ((*p)->device == device) {
            struct pool_count *dead = *p;
            *p = dead->next;
            free(dead);
        } else {
            p = &(*p)->next;
        }
    }
    pthread_mutex_unlock(&lock);
    if (gone) {
        gone->destroy_device(device, alloc);
        free(gone);
    }
}

static PFN_vkVoidFunction device_hook(const char *name) {
#define HOOK(fn) if (!strcmp(name, "vk" #fn)) return (PFN_vkVoidFunction)pool_limit_##fn
    HOOK(CreateDescriptorPool);
    HOOK(DestroyDescriptorPool);
    HOOK(ResetDescriptorPool);
    HOOK(AllocateDescriptorSets);
    HOOK(FreeDescriptorSets);
    HOOK(DestroyDevice);
#undef HOOK
    return NULL;
}

EXPORT VKAPI_ATTR PFN_vkVoidFunction VKAPI_CALL vkGetDeviceProcAddr(VkDevice device, const char *name);
EXPORT VKAPI_ATTR PFN_vkVoidFunction VKAPI_CALL vkGetInstanceProcAddr(VkInstance instance, const char *name);

static VKAPI_ATTR VkResult VKAPI_CALL pool_limit_CreateInstance(
    const VkInstanceCreateInfo *info, const VkAllocationCallbacks *alloc, VkInstance *instance) {
    VkLayerInstanceCreateInfo *chain = (VkLayerInstanceCreateInfo *)info->pNext;
    while (chain && !(chain->sType == VK_STRUCTURE_TYPE_LOADER_INSTANCE_CREATE_INFO &&
                      chain->function == VK_LAYER_LINK_INFO))
        chain = (VkLayerInstanceCreateInfo *)chain->pNext;
    if (!chain) return VK_ERROR_INITIALIZATION_FAILED;
    PFN_vkGetInstanceProcAddr next_gipa = chain->u.pLayerInfo->pfnNextGetInstanceProcAddr;
    chain->u.pLayerInfo = chain->u.pLayerInfo->pNext; /* the next layer down takes its own link */
    PFN_vkCreateInstance create = (PFN_vkCreateInstance)next_gipa(VK_NULL_HANDLE, "vkCreateInstance");
    VkResult result = create(info, alloc, instance);
    if (result != VK_SUCCESS) return result;
    struct instance_link *link = calloc(1, sizeof *link);
    if (!link) return VK_ERROR_OUT_OF_HOST_MEMORY;
    link->key = key_of(*instance);
    link->instance = *instance;
    link->next_gipa = next_gipa;
    link->next_destroy = (PFN_vkDestroyInstance)next_gipa(*instance, "vkDestroyInstance");
    pthread_mutex_lock(&lock);
    link->next = instances;
    instances = link;
    pthread_mutex_unlock(&lock);
    return VK_SUCCESS;
}

static VKAPI_ATTR void VKAPI_CALL pool_limit_DestroyInstance(VkInstance instance, const VkAllocationCallbacks *alloc) {
    DispatchKey key = key_of(instance);
    pthread_mutex_lock(&lock);
    struct instance_link **it = &instances;
    while (*it && (*it)->key != key) it = &(*it)->next;
    struct instance_link *gone = *it;
    if (gone) *it = gone->next;
    pthread_mutex_unlock(&lock);
    if (gone) {
        gone->next_destroy(instance, alloc);
        free(gone);
    }
}

static VKAPI_ATTR VkResult VKAPI_CALL pool_limit_CreateDevice(
    VkPhysicalDevice physical, const VkDeviceCreateInfo *info, const VkAllocationCallbacks *alloc,
    VkDevice *device) {
    VkLayerDeviceCreateInfo *chain = (VkLayerDeviceCreateInfo *)info->pNext;
    while (chain && !(chain->sType == VK_STRUCTURE_TYPE_LOADER_DEVICE_CREATE_INFO &&
                      chain->function == VK_LAYER_LINK_INFO))
        chain = (VkLayerDeviceCreateInfo *)chain->pNext;
    if (!chain) return VK_ERROR_INITIALIZATION_FAILED;
    PFN_vkGetInstanceProcAddr next_gipa = chain->u.pLayerInfo->pfnNextGetInstanceProcAddr;
    PFN_vkGetDeviceProcAddr next_gdpa = chain->u.pLayerInfo->pfnNextGetDeviceProcAddr;
    chain->u.pLayerInfo = chain->u.pLayerInfo->pNext;
    struct instance_link *owner = find_instance(key_of(physical)); /* a physical device shares its instance's key */
    PFN_vkCreateDevice create = (PFN_vkCreateDevice)next_gipa(owner ? owner->instance : VK_NULL_HANDLE, "vkCreateDevice");
    VkResult result = create(physical, info, alloc, device);
    if (result != VK_SUCCESS) return result;
    struct device_link *link = calloc(1, sizeof *link);
    if (!link) return VK_ERROR_OUT_OF_HOST_MEMORY;
    link->key = key_of(*device);
    link->next_gdpa = next_gdpa;
#define NEXT(field, fn) link->field = (PFN_vk##fn)next_gdpa(*device, "vk" #fn)
    NEXT(destroy_device, DestroyDevice);
    NEXT(create_pool, CreateDescriptorPool);
    NEXT(destroy_pool, DestroyDescriptorPool);
    NEXT(reset_pool, ResetDescriptorPool);
    NEXT(allocate_sets, AllocateDescriptorSets);
    NEXT(free_sets, FreeDescriptorSets);
#undef NEXT
    pthread_mutex_lock(&lock);
    link->next = devices;
    devices = link;
    pthread_mutex_unlock(&lock);
    return VK_SUCCESS;
}

EXPORT VKAPI_ATTR PFN_vkVoidFunction VKAPI_CALL vkGetDeviceProcAddr(VkDevice device, const char *name) {
    PFN_vkVoidFunction hook = device_hook(name);
    if (hook) return hook;
    if (!strcmp(name, "vkGetDeviceProcAddr")) return (PFN_vkVoidFunction)vkGetDeviceProcAddr;
    struct device_link *d = device ? find_device(key_of(device)) : NULL;
    return d ? d->next_gdpa(device, name) : NULL;
}

EXPORT VKAPI_ATTR PFN_vkVoidFunction VKAPI_CALL vkGetInstanceProcAddr(VkInstance instance, const char *name) {
    if (!strcmp(name, "vkGetInstanceProcAddr")) return (PFN_vkVoidFunction)vkGetInstanceProcAddr;
    if (!strcmp(name, "vkGetDeviceProcAddr")) return (PFN_vkVoidFunction)vkGetDeviceProcAddr;
    if (!strcmp(name, "vkCreateInstance")) return (PFN_vkVoidFunction)pool_limit_CreateInstance;
    if (!strcmp(name, "vkDestroyInstance")) return (PFN_vkVoidFunction)pool_limit_DestroyInstance;
    if (!strcmp(name, "vkCreateDevice")) return (PFN_vkVoidFunction)pool_limit_CreateDevice;
    PFN_vkVoidFunction hook = device_hook(name);
    if (hook) return hook;
    struct instance_link *it = instance ? find_instance(key_of(instance)) : NULL;
    return it ? it->next_gipa(instance, name) : NULL;
}
