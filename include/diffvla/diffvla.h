/* DiffVLA++ Runtime: the C API.
 *
 * A C99 interface to the planner: open a model file (from a path or from caller memory), set the
 * options, compile, bind the caller's camera buffers and small inputs, run planning cycles and read
 * each cycle's result into caller-owned, fixed-size structs. No C++ type and no exception crosses
 * it: every call returns a dvr_status, and a failed call leaves a one-line English message that
 * dvr_last_error() returns on the calling thread (and dvr_planner_error() on the handle).
 *
 * Memory and threads (docs/INTEGRATION.md): dvr_compile allocates everything a cycle needs (the
 * arena, the worker threads, the asynchronous planner's second plan); dvr_run_cycle,
 * dvr_read_result and dvr_read_topk perform no heap allocation. One handle is used by one thread
 * at a time; distinct handles are independent.
 *
 * ABI: the API version is DVR_API_VERSION (major << 16 | minor); a library whose major differs
 * from the header's is refused by dvr_open_* (DVR_ERR_ABI). Every struct the caller passes begins
 * with `struct_size`, set by its *_init function; a call given a struct of another size fails
 * with DVR_ERR_ABI, so a caller built against another layout never reads or writes past it. A
 * change of any struct's layout changes the major version.
 *
 * A failed dvr_run_cycle leaves no result: dvr_read_result and dvr_read_topk then fail with
 * DVR_ERR_STATE until a cycle is handled, so a stale plan is never read as the current one.
 */
#ifndef DIFFVLA_DIFFVLA_H
#define DIFFVLA_DIFFVLA_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#if defined(__GNUC__)
#define DVR_API __attribute__((visibility("default")))
#else
#define DVR_API
#endif

#define DVR_API_VERSION_MAJOR 1
#define DVR_API_VERSION_MINOR 0
#define DVR_API_VERSION ((DVR_API_VERSION_MAJOR << 16) | DVR_API_VERSION_MINOR)

/* Fixed capacities of the result structs. A model whose trajectories have more poses, or whose
 * scorer has more metrics, is refused at dvr_compile. */
#define DVR_MAX_POSES 16
#define DVR_MAX_METRICS 8
#define DVR_MAX_DIMS 8
#define DVR_REASON_CHARS 256
#define DVR_NAME_CHARS 64
#define DVR_NODE_CHARS 128

typedef enum dvr_status {
  DVR_OK = 0,
  DVR_ERR_INVALID_ARGUMENT = 1, /* a null pointer, an unknown name, a value out of range */
  DVR_ERR_IO = 2,               /* the model file cannot be read */
  DVR_ERR_FORMAT = 3,           /* the model file is malformed or fails verification */
  DVR_ERR_BUDGET = 4,           /* the memory budget is too small (the message says the need) */
  DVR_ERR_UNSUPPORTED = 5,      /* e.g. an ISA level this CPU lacks, a model this API cannot hold */
  DVR_ERR_STATE = 6,            /* a call out of order (e.g. a cycle before dvr_compile) */
  DVR_ERR_ABI = 7,              /* a struct_size or API major version that does not match */
  DVR_ERR_INTERNAL = 8          /* anything else; the message says what */
} dvr_status;

/* A cycle's outcome (the output contract): only DVR_CYCLE_OK carries a plan. */
typedef enum dvr_cycle_status {
  DVR_CYCLE_OK = 0,
  DVR_CYCLE_INVALID_INPUT = 1,      /* an input failed validation: the cycle was not run */
  DVR_CYCLE_NO_VALID_CANDIDATE = 2, /* no E2E candidate is finite */
  DVR_CYCLE_FILTER_INACTIVE = 3,    /* the drivable-area filter could judge no candidate */
  DVR_CYCLE_NON_FINITE_PLAN = 4,    /* the chosen trajectory or its score is not finite */
  DVR_CYCLE_DEADLINE_EXCEEDED = 5   /* the cycle passed its deadline and was stopped */
} dvr_cycle_status;

typedef enum dvr_source { DVR_SOURCE_NONE = 0, DVR_SOURCE_E2E = 1, DVR_SOURCE_VLA = 2 } dvr_source;

/* The arbiter's decision (weights/VLA.md "Scoring and arbiter"). */
typedef enum dvr_arbiter_reason {
  DVR_ARBITER_NO_VLA_BRANCH = -1, /* the plan has no arbiter (E2E only) */
  DVR_ARBITER_VLA_SCORES_HIGHER = 0,
  DVR_ARBITER_E2E_SCORES_HIGHER = 1,
  DVR_ARBITER_TIE = 2,
  DVR_ARBITER_VLA_UNAVAILABLE = 3,
  DVR_ARBITER_VLA_NOT_FINITE = 4,
  DVR_ARBITER_E2E_FAILED = 5
} dvr_arbiter_reason;

typedef enum dvr_isa {
  DVR_ISA_BEST = -1, /* the best level this CPU supports */
  DVR_ISA_SCALAR = 0,
  DVR_ISA_AVX2 = 1,
  DVR_ISA_AVX2_VNNI = 2,
  DVR_ISA_AVX512 = 3,
  DVR_ISA_NEON = 4,
  DVR_ISA_NEON_DOTPROD = 5,
  DVR_ISA_NEON_I8MM = 6
} dvr_isa;

typedef enum dvr_profile { DVR_PROFILE_EXACT = 0, DVR_PROFILE_FAST = 1 } dvr_profile;

typedef enum dvr_vla_rate {
  DVR_VLA_OFF = 0,         /* the E2E branch alone */
  DVR_VLA_EVERY_CYCLE = 1, /* both branches and the arbiter in every cycle */
  DVR_VLA_ASYNC = 2        /* the VLA branch on a worker, at most every vla_every cycles */
} dvr_vla_rate;

typedef enum dvr_dtype {
  DVR_DTYPE_F32 = 0,
  DVR_DTYPE_F16 = 1,
  DVR_DTYPE_I8 = 24,
  DVR_DTYPE_I32 = 26,
  DVR_DTYPE_U8 = 1000
} dvr_dtype;

typedef enum dvr_pixel_format {
  DVR_PIXEL_RGB = 0, /* interleaved R, G, B bytes */
  DVR_PIXEL_BGR = 1, /* interleaved B, G, R bytes */
  DVR_PIXEL_NV12 = 2 /* Y plane + interleaved UV plane at half resolution (BT.601 limited range) */
} dvr_pixel_format;

typedef struct dvr_planner dvr_planner;

/* The enums cross the API as 32-bit integers: a build with -fshort-enums would not match the
 * library and is refused here. */
typedef char dvr_enum_size_check[sizeof(dvr_status) == 4 ? 1 : -1];

typedef struct dvr_options {
  uint32_t struct_size;             /* sizeof(dvr_options): set by dvr_options_init */
  uint64_t budget_bytes;            /* 0: no limit */
  int32_t budget_includes_weights;  /* count the mapped weights against the budget */
  int32_t threads;                  /* 0: the CPUs this process may run on */
  int32_t isa;                      /* dvr_isa */
  int32_t profile;                  /* dvr_profile */
  int32_t vla_rate;                 /* dvr_vla_rate (DVR_VLA_OFF when the file has no VLA) */
  int32_t vla_every;                /* asynchronous: a VLA pass starts at most every N cycles */
  int32_t vla_threads;              /* asynchronous: the VLA plan's threads (0: half) */
  double staleness_ms;              /* asynchronous: older VLA results are not offered */
  double deadline_ms;               /* per-cycle deadline (0: none) */
  int32_t stop_at_deadline;         /* stop a late cycle (DVR_CYCLE_DEADLINE_EXCEEDED) */
  int32_t profiling;                /* time every node of every cycle */
  int32_t spin_us;                  /* how long a waiting worker spins before it sleeps */
  int32_t fifo_priority;            /* SCHED_FIFO priority of the workers (0: default policy) */
  const int32_t* cpus;              /* CPUs to pin thread t to (cpus[t % n_cpus]); may be NULL */
  int32_t n_cpus;
  int32_t prefault;                 /* read every weight page at compile */
  int32_t lock_memory;              /* mlock weights, constants and arena */
  int32_t huge_pages;               /* transparent huge pages for a large arena */
  int32_t warm_up;                  /* run one cycle at the end of compile */
} dvr_options;

/* A caller-owned camera image, read in place by every cycle until rebound or unbound.
 * RGB / BGR: `data` holds `height` rows of 3 * width bytes, `stride` bytes apart (0: packed).
 * NV12: `data` is the Y plane (`stride` >= width, 0: width) and `uv` the interleaved U, V plane
 * of ceil(height / 2) rows of 2 * ceil(width / 2) bytes, `uv_stride` apart (0: packed). NV12 is
 * converted with BT.601 limited range in integer arithmetic (kernels/image/pixel_format.h): the
 * result is the same on every ISA. width and height must equal the input's. */
typedef struct dvr_image {
  uint32_t struct_size; /* sizeof(dvr_image): set by dvr_image_init */
  int32_t format;       /* dvr_pixel_format */
  int32_t width, height;
  const uint8_t* data;
  int64_t stride;
  const uint8_t* uv;
  int64_t uv_stride;
} dvr_image;

/* An input or output tensor of the compiled cycle plan. `name` stays valid until the next
 * dvr_compile or dvr_close. */
typedef struct dvr_tensor_info {
  uint32_t struct_size; /* sizeof(dvr_tensor_info): set by dvr_tensor_info_init */
  const char* name;
  int32_t dtype; /* dvr_dtype */
  int32_t rank;
  int64_t shape[DVR_MAX_DIMS];
  uint64_t bytes;
} dvr_tensor_info;

/* The ego pose in a fixed odometry frame (metres, radians counter-clockwise from +x). */
typedef struct dvr_pose {
  double x, y, yaw;
} dvr_pose;

/* One cycle's result, in the caller's memory. */
typedef struct dvr_result {
  uint32_t struct_size;             /* sizeof(dvr_result): set by dvr_result_init */
  int32_t status;                   /* dvr_cycle_status */
  char status_reason[DVR_REASON_CHARS]; /* why the cycle failed ("" when ok; truncated) */
  int64_t cycle;                    /* 0, 1, ...: the cycle this result is of */
  double cycle_ms;                  /* wall time of the cycle plan's run */
  /* The plan (status DVR_CYCLE_OK only; otherwise source NONE, chosen_index -1, n_poses 0). */
  int32_t source;                   /* dvr_source */
  int32_t chosen_index;             /* the vocabulary entry (E2E), -1 otherwise */
  float chosen_score;               /* its ranking score (NaN when failed) */
  int32_t n_poses;
  float trajectory[DVR_MAX_POSES][3]; /* (x m, y m, heading rad) per pose, ego frame */
  int32_t n_metrics;                /* the scorer's sub-scores (dvr_metric_name) */
  float sub_scores[DVR_MAX_METRICS]; /* of the chosen trajectory */
  /* The scorer and the drivable-area filter over the E2E vocabulary. */
  float e2e_score;                  /* s^E2E: the best surviving entry's ranking score */
  int32_t candidates, valid, informative, kept, dropped, all_dropped;
  /* The VLA branch and the arbiter. */
  int32_t arbiter_reason;           /* dvr_arbiter_reason */
  int32_t vla_rate;                 /* dvr_vla_rate the planner runs at */
  int32_t vla_available;            /* a VLA trajectory was offered to the arbiter */
  int32_t vla_stale;                /* asynchronous: the latest result was past the staleness limit */
  float vla_score;                  /* s^VLA of the trajectory offered (NaN when none was) */
  int64_t vla_pass, vla_input_cycle; /* which VLA pass, computed from which cycle's inputs (-1) */
  double vla_age_ms;                /* time since those inputs */
  /* The deadline (dvr_options.deadline_ms). */
  int32_t deadline_overrun;
  double overrun_ms;
  char overrun_stage[DVR_NAME_CHARS]; /* the stage running when it passed ("" if none) */
  char overrun_node[DVR_NODE_CHARS];  /* the plan node running then (truncated) */
} dvr_result;

/* One of the top-k E2E candidates. */
typedef struct dvr_candidate {
  uint32_t struct_size; /* sizeof(dvr_candidate): set by dvr_candidate_init */
  int32_t index;        /* vocabulary entry */
  float rank_score;
  int32_t kept;         /* survived the drivable-area filter */
  int32_t n_poses;
  float trajectory[DVR_MAX_POSES][3];
  int32_t n_metrics;
  float sub_scores[DVR_MAX_METRICS];
} dvr_candidate;

/* Versions. dvr_api_version() is the library's DVR_API_VERSION; dvr_version_string() the
 * runtime's version, git revision and compiler, e.g. "0.1.0 (a1b2c3d, GNU 12.2.0)". */
DVR_API uint32_t dvr_api_version(void);
DVR_API const char* dvr_version_string(void);
DVR_API const char* dvr_status_name(dvr_status status);
DVR_API const char* dvr_cycle_status_name(int32_t cycle_status);
/* The message of the last failed call on this thread ("" if none). */
DVR_API const char* dvr_last_error(void);

DVR_API void dvr_options_init(dvr_options* options);
DVR_API void dvr_image_init(dvr_image* image);
DVR_API void dvr_tensor_info_init(dvr_tensor_info* info);
DVR_API void dvr_result_init(dvr_result* result);
DVR_API void dvr_candidate_init(dvr_candidate* candidate);

/* Opens a model file: maps and validates it (every tensor's checksum unless verify is 0).
 * `api_version` is the caller's DVR_API_VERSION. */
DVR_API dvr_status dvr_open_file(const char* path, int verify, uint32_t api_version,
                                 dvr_planner** out);
/* The same over a file image in caller memory, which must stay valid and unchanged until
 * dvr_close; `bytes` must be 64-byte aligned (the tensors are read in place). */
DVR_API dvr_status dvr_open_memory(const void* bytes, size_t size, int verify,
                                   uint32_t api_version, dvr_planner** out);
/* Closes a handle (NULL is ignored); waits for a running VLA pass. */
DVR_API void dvr_close(dvr_planner* planner);
/* The message of the handle's last failed call ("" if none). */
DVR_API const char* dvr_planner_error(const dvr_planner* planner);

/* Builds and compiles the plan(s) for `options`; may be called again to recompile (bindings are
 * then cleared). */
DVR_API dvr_status dvr_compile(dvr_planner* planner, const dvr_options* options);

/* The cycle plan's inputs (is_output 0) or outputs (1). */
DVR_API dvr_status dvr_tensor_count(const dvr_planner* planner, int is_output, size_t* count);
DVR_API dvr_status dvr_tensor_at(const dvr_planner* planner, int is_output, size_t index,
                                 dvr_tensor_info* info);
DVR_API dvr_status dvr_tensor_find(const dvr_planner* planner, int is_output, const char* name,
                                   dvr_tensor_info* info);
/* The scorer's metric names, in the order of the sub-scores. */
DVR_API dvr_status dvr_metric_name(const dvr_planner* planner, size_t index, const char** name);

/* Binds a camera image to input `name` ("image.<CAM>"): every later cycle reads it in place.
 * image NULL unbinds (the input's arena copy is read again). The image is validated here. */
DVR_API dvr_status dvr_bind_image(dvr_planner* planner, const char* name, const dvr_image* image);
/* Binds a caller-owned buffer of exactly the input's bytes (e.g. "ego_status", 32 floats; the
 * layout is docs/SCENE_FORMAT.md's): every cycle validates and copies it into the plan at its
 * start, so the caller may rewrite it between cycles. data NULL unbinds. */
DVR_API dvr_status dvr_bind_input(dvr_planner* planner, const char* name, const void* data,
                                  size_t bytes);
/* Copies `bytes` into input `name` now (an alternative to binding). */
DVR_API dvr_status dvr_set_input(dvr_planner* planner, const char* name, const void* data,
                                 size_t bytes);

/* One planning cycle at time `time_ms` (any fixed origin) and ego pose `pose` (NULL: the origin).
 * Returns DVR_OK when the cycle was handled, whatever its dvr_cycle_status: read it with
 * dvr_read_result. No heap allocation. */
DVR_API dvr_status dvr_run_cycle(dvr_planner* planner, double time_ms, const dvr_pose* pose);
/* The last cycle's result. No heap allocation. */
DVR_API dvr_status dvr_read_result(const dvr_planner* planner, dvr_result* result);
/* The last cycle's top-k E2E candidates, best first: writes min(k, capacity) entries and sets
 * *count to that number (0 when the cycle failed before scoring). No heap allocation. */
DVR_API dvr_status dvr_read_topk(const dvr_planner* planner, dvr_candidate* out, size_t capacity,
                                 size_t* count);
/* Raw view of output `name` of the last cycle (valid until the next cycle). */
DVR_API dvr_status dvr_output_data(const dvr_planner* planner, const char* name,
                                   const void** data, uint64_t* bytes);
/* Asynchronous mode: blocks until no VLA pass is running (DVR_OK at once otherwise). */
DVR_API dvr_status dvr_wait_vla_idle(dvr_planner* planner);

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* DIFFVLA_DIFFVLA_H */
