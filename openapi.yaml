openapi: 3.1.0
info:
  title: workcell
  version: 0.1.0
  description: |
    Vision-guided robot workcell: post an image, get where the part is, the hand pose, every joint
    solution and the gripper command. Metres and radians unless a field says `_deg`, `_mm` or `_px`;
    4×4 matrices are row-major with columns n, o, a, p.

    Every error has the shape {"error": {"code", "numeric_code", "message", "details"}}, including
    unknown paths (404 NOT_FOUND) and methods a route does not take (405 METHOD_NOT_ALLOWED, with Allow).
    Error table — CODE (HTTP status, numeric code):
    - BAD_JSON (400, 10)
    - NOT_FINITE (400, 11)
    - BAD_JOINTS (400, 12)
    - BAD_MATRIX (400, 13)
    - BAD_ARGUMENT (400, 14)
    - CORRUPT_IMAGE (400, 15)
    - TRUNCATED_IMAGE (400, 16)
    - EMPTY_IMAGE (400, 17)
    - ZERO_SIZE_IMAGE (400, 18)
    - IMAGE_SIZE_MISMATCH (400, 19)
    - CURRENT_REQUIRED (400, 20)
    - BAD_INPUT (400, 21)
    - BAD_CONFIG (400, 22)
    - UNKNOWN_ROBOT (400, 23)
    - UNKNOWN_TAG_FAMILY (400, 24)
    - UNKNOWN_BOARD (400, 25)
    - MALFORMED_REQUEST (400, 26)
    - UNAUTHORIZED (401, 70)
    - NOT_FOUND (404, 71)
    - METHOD_NOT_ALLOWED (405, 73)
    - WRITES_DISABLED (403, 74)
    - BODY_TIMEOUT (408, 75)
    - URI_TOO_LONG (414, 76)
    - TOO_MANY_ATTEMPTS (429, 68)
    - HEADERS_TOO_LARGE (431, 77)
    - FORBIDDEN_ORIGIN (403, 79)
    - UNKNOWN_CAMERA (404, 78)
    - CALIBRATION_NOT_WRITTEN (409, 72)
    - IMAGE_TOO_LARGE (413, 30)
    - BODY_TOO_LARGE (413, 31)
    - UNSUPPORTED_IMAGE (415, 40)
    - UNSUPPORTED_MEDIA_TYPE (415, 41)
    - UNREACHABLE (422, 50)
    - NO_TARGET (422, 51)
    - UNKNOWN_TARGET (422, 52)
    - OUTSIDE_WORKSPACE (422, 53)
    - OUTSIDE_JOINT_LIMITS (422, 54)
    - TOO_UNCERTAIN (422, 55)
    - AMBIGUOUS_POSE (422, 56)
    - PART_TOO_WIDE (422, 57)
    - TOUCHING_PARTS (422, 85)
    - DEGENERATE_SAMPLES (422, 58)
    - TOO_FEW_VIEWS (422, 59)
    - UNANALYSABLE_IMAGE (422, 83)
    - DAMAGED_IMAGE (422, 84)
    - TOO_FEW_SAMPLES (422, 80)
    - PURE_TRANSLATION (422, 81)
    - SINGLE_ROTATION_AXIS (422, 82)
    - OVERLOADED (503, 60)
    - TIMEOUT (504, 61)
    - NO_FRAME (503, 62)
    - STALE_FRAME (503, 63)
    - CAMERA_DOWN (503, 64)
    - BUSY (409, 65)
    - SEQ_REUSED (409, 67)
    - JOURNAL_DOWN (503, 66)
    - NOT_CONFIGURED (500, 91)
    - INTERNAL (500, 90)
servers:
  - url: http://127.0.0.1:8080
paths:
  /:
    get:
      operationId: console
      summary: The browser console (pick, cell, calibration and metrics pages; embedded, calls only this API)
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The console page.
          content:
            text/html:
              schema: {type: string}
              example: "<!doctype html>"
  /console/app.js:
    get:
      operationId: consoleScript
      summary: The console's script
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: JavaScript.
          content:
            text/javascript:
              schema: {type: string}
              example: "\"use strict\";"
  /console/app.css:
    get:
      operationId: consoleStyle
      summary: The console's style sheet
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: CSS.
          content:
            text/css:
              schema: {type: string}
              example: ":root {}"
  /healthz:
    get:
      operationId: healthz
      summary: Liveness
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The process is up.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Health"}
              example: {status: ok, version: 0.1.0}
  /readyz:
    get:
      operationId: readyz
      summary: Readiness (the cell is loaded and validated)
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: Ready.
          content:
            application/json:
              schema:
                type: object
                required: [status, cell, workers, warnings]
                properties:
                  status: {type: string, enum: [ready]}
                  cell: {type: string, description: The cell file's name.}
                  workers: {type: integer}
                  warnings: {type: array, items: {type: string}, description: "What an operator must see, e.g. bound beyond loopback without a token."}
              example: {status: ready, cell: demo.toml, workers: 2, warnings: []}
  /metrics:
    get:
      operationId: metrics
      summary: Prometheus text metrics (requests, latency histograms per route and per pipeline stage)
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: Metrics.
          content:
            text/plain:
              schema: {type: string}
              example: "workcell_requests_total{route=\"/v1/pick\",status=\"200\"} 3"
  /v1/cell:
    get:
      operationId: cell
      summary: Cell summary and a hash of each configuration file
      description: >-
        `tag_search` is where tags are searched (`image`, `foreground` or `candidates`: `tags.search = "auto"`
        resolved at load), `tag_coarse_decimate` the two-pass search's coarse decimation (null otherwise),
        `tag_search_note` why.
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: Summary.
          content:
            application/json:
              schema: {type: object}
              example: {robot: irb120, parts: [washer, bracket], file: demo.toml, files: [{file: demo.toml, fnv1a64: 0123456789abcdef}, {file: ../cameras/demo_1280x720.yaml, fnv1a64: 0123456789abcdef}], tag_family: tag36h11, tag_search: foreground, tag_coarse_decimate: null, tag_search_note: "tags.search = \"foreground\""}
  /v1/cell/resolved:
    get:
      operationId: cellResolved
      summary: The served cell with every default filled in (as `workcell cell check` prints it)
      description: >-
        Camera model (intrinsics, distortion), work plane, mounting, robot, tool, safety box, tagged objects,
        vision and tag settings, camera sources, file hashes, and `part_library`: each part's top-face outline and
        holes in its object frame (m; origin at the centroid, x along the principal axis) with its grasps.
        Token-guarded when a token is set.
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The resolved cell.
          content:
            application/json:
              schema: {type: object, required: [file, files, camera, plane, parts, part_library, tags, robot, cameras]}
              example: {file: demo.toml, files: [{file: demo.toml, fnv1a64: 0123456789abcdef}], camera: {fx_px: 1000.0, fy_px: 1000.0, cx_px: 640.0, cy_px: 360.0, distortion: [-0.12, 0.05, 0.0005, -0.0003, 0.0], width_px: 1280, height_px: 720}, plane: null, parts: [], part_library: [], part_analysis: false, tags: {family: tag36h11}, robot: null, cameras: []}
        "401":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/cell/check:
    post:
      operationId: cellCheck
      summary: Validate a cell file before deploying it (bearer token when configured)
      description: |
        The body is a cell file's TOML text. Its file references resolve from the served cell's folder
        and must lie inside the calibration folder above it. Nothing is loaded into the service: the
        answer is the summary of the cell the file would load, or 400 BAD_CONFIG with `details.key`.
      security:
        - {}
        - bearer: []
      requestBody:
        required: true
        content:
          text/plain:
            schema: {type: string}
            example: "camera = \"../cameras/demo_1280x720.yaml\"\nparts = \"../parts.toml\"\ncamera_from_plane = [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 0.5], [0, 0, 0, 1]]\n[vision]\nthreshold = \"otsu\"\n"
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The summary of the cell the file would load.
          content:
            application/json:
              schema: {type: object, required: [camera, file, files, parts, robot, tag_family, tag_search, tag_coarse_decimate, tag_search_note]}
              example: {camera: {fx_px: 1000.0, fy_px: 1000.0, height_px: 720, width_px: 1280}, file: "(posted cell).toml", files: [], parts: [washer], robot: null, tag_family: tag36h11, tag_search: image, tag_coarse_decimate: null, tag_search_note: "auto: the whole image (no tags.default_size_m: an unlisted tag could be any size)"}
        "400":
          description: A bad key (BAD_CONFIG, with `details.key`), or a body that is not UTF-8.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/cell/reload:
    post:
      operationId: cellReload
      summary: Put the served cell's files, as they are on disk now, in effect (bearer token when configured)
      description: |
        The cell file and every file it names are loaded again and checked; the new cell serves the next
        request and requests in flight finish on the old one. A bad file is 400 BAD_CONFIG with the file
        and `details.key`, and the running cell stays. A calibration write or restore reloads by itself.
      security:
        - {}
        - bearer: []
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The cell now in effect and the files whose content changed (as the cell names them, sorted).
          content:
            application/json:
              schema: {type: object, required: [cell, changed]}
              example: {cell: {camera: {fx_px: 1000.0, fy_px: 1000.0, height_px: 720, width_px: 1280}, file: demo.toml, files: [], parts: [washer], robot: irb120, tag_family: tag36h11, tag_search: foreground, tag_coarse_decimate: null, tag_search_note: "tags.search = \"foreground\""}, changed: [../cameras/demo_1280x720.yaml]}
        "400":
          description: A bad key in the cell or one of its files (BAD_CONFIG, with `details.key`); the running cell stays.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/pick:
    post:
      operationId: pick
      summary: Plan a pick from an image
      parameters:
        - {name: current_deg, in: query, required: false, schema: {type: string}, example: "0,10,-20,0,60,0"}
        - {name: camera, in: query, required: false, schema: {type: string}, description: "A camera of the cell: work on its latest fresh frame instead of an image (send no body; with a body 400; 404 UNKNOWN_CAMERA; 503 NO_FRAME, STALE_FRAME, CAMERA_DOWN). The answer then carries x-frame-camera, x-frame-seq, x-frame-age-ms."}
        - {name: target, in: query, required: false, schema: {type: string}, example: bracket}
        - {name: overlay, in: query, required: false, schema: {type: string, enum: ["0", "1", "false", "true"]}, description: "1: the answer (and a refusal's details) carries `overlay`, what to draw over the image in pixels: every blob's contour, centroid, axis and verdict; every tag's corners and projected axes; the target's blob, object axes, grasp point and pre-grasp point (the approach), projected through the camera model with distortion."}
      requestBody:
        required: true
        content:
          image/png:
            schema: {type: string, format: binary}
          image/jpeg:
            schema: {type: string, format: binary}
          application/octet-stream:
            schema: {type: string, format: binary}
          multipart/form-data:
            schema:
              type: object
              required: [image]
              properties:
                image: {type: string, format: binary}
                request: {$ref: "#/components/schemas/PickRequest"}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: A plan with status OK.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/PickPlan"}
              example: {status: OK, target: {kind: tag, method: tag_and_silhouette, name: plate, tag_id: 5, confidence: 1.0, status: OK, reason: null}, alternatives: [], grasp: {joints_deg: [-7.353, 44.954, 34.959, 0.0, 10.087, 32.546]}, warnings: [], timings_ms: {decode: 4.5, tags: 4.8, parts: 4.8, tag_poses: 0.1, plan: 0.2, total: 14.4}, config_hash: 7f065e1e4c16c474}
        "400":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "413":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "415":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "422":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "503":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "504":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/locate:
    post:
      operationId: locate
      summary: Tags (poses, ambiguity, σ), tag bundles and parts in an image
      requestBody:
        required: true
        content:
          image/png:
            schema: {type: string, format: binary}
          image/jpeg:
            schema: {type: string, format: binary}
          application/octet-stream:
            schema: {type: string, format: binary}
          multipart/form-data:
            schema:
              type: object
              required: [image]
              properties:
                image: {type: string, format: binary}
                request: {$ref: "#/components/schemas/PickRequest"}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: Located tags and parts.
          content:
            application/json:
              schema:
                type: object
                required: [tags, bundles, parts, warnings, timings_ms]
                properties:
                  tags: {type: array}
                  bundles: {type: array}
                  parts: {type: array}
                  warnings: {type: array, items: {type: string}}
                  timings_ms: {$ref: "#/components/schemas/StageTimings"}
              example: {tags: [], bundles: [], parts: [], warnings: [], timings_ms: {decode: 4.5, tags: 4.8, parts: 4.7, tag_poses: 0.1, plan: 0, total: 14.1}}
        "400":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "413":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "415":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "503":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/analyze:
    post:
      operationId: analyze
      summary: Blobs and recognised parts with camera_from_object
      description: >-
        `segmentation` names the method that made the mask (`auto` says which it chose). Every blob has a
        `verdict` (part, split, touching, unrecognised, border, not_measurable, tag) and, unless it is a whole
        recognised part, a `reason`; pieces split from touching parts follow the original blobs, and their
        parts have `touching: true`.
      requestBody:
        required: true
        content:
          image/png:
            schema: {type: string, format: binary}
          image/jpeg:
            schema: {type: string, format: binary}
          application/octet-stream:
            schema: {type: string, format: binary}
          multipart/form-data:
            schema:
              type: object
              required: [image]
              properties:
                image: {type: string, format: binary}
                request: {$ref: "#/components/schemas/PickRequest"}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: Analysis.
          content:
            application/json:
              schema: {type: object, required: [blobs, parts, warnings]}
              example: {width_px: 1280, height_px: 720, blobs: [], parts: [], warnings: []}
        "400":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "413":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "415":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "503":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/fk:
    post:
      operationId: fk
      summary: Forward kinematics of the cell's robot
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              properties:
                joints_deg: {type: [array, "null"], items: {type: number}}
                joints_rad: {type: [array, "null"], items: {type: number}}
            example: {joints_deg: [10, 20, -30, 40, 50, 60]}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: Flange pose.
          content:
            application/json:
              schema: {type: object, required: [matrix, position_m, rpy_deg, quat_xyzw]}
              example: {matrix: [[1, 0, 0, 0.3], [0, 1, 0, 0], [0, 0, 1, 0.5], [0, 0, 0, 1]], position_m: [0.3, 0, 0.5], rpy_deg: [0, 0, 0], quat_xyzw: [0, 0, 0, 1]}
        "400":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/ik:
    post:
      operationId: ik
      summary: Every inverse-kinematics solution, ranked
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              required: [matrix]
              properties:
                matrix: {type: array, items: {type: array, items: {type: number}}}
                current_deg: {type: [array, "null"], items: {type: number}}
            example: {matrix: [[1, 0, 0, 0.3], [0, -1, 0, 0], [0, 0, -1, 0.3], [0, 0, 0, 1]]}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: Solutions.
          content:
            application/json:
              schema: {type: object, required: [solver, solutions, degenerate]}
              example: {solver: closed_form, degenerate: false, solutions: []}
        "400":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "422":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/gripper:
    post:
      operationId: gripper
      summary: Fuzzy gripper command
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              required: [width_m, mass_kg, fragility, confidence]
              properties:
                width_m: {type: number}
                mass_kg: {type: number}
                fragility: {type: number}
                confidence: {type: number}
            example: {width_m: 0.03, mass_kg: 0.5, fragility: 0.1, confidence: 0.9}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: Command.
          content:
            application/json:
              schema: {type: object, required: [opening_m, force_n, speed_m_s]}
              example: {opening_m: 0.035, force_n: 88.75, speed_m_s: 0.13}
        "400":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "422":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/calibrate/camera:
    post:
      operationId: calibrateCamera
      summary: Camera intrinsics from uploaded board views (bearer token when configured)
      description: |
        multipart/form-data: one `request` part (JSON, below) and one `image` part per view (the part's
        file name names the view). With `write: true` the result replaces the cell's camera file
        atomically (the old one kept as `.bak`; refused with 409 CALIBRATION_NOT_WRITTEN when the file
        holds a lower RMS, unless `force`). The running service keeps its camera until restarted.
      security:
        - {}
        - bearer: []
      requestBody:
        required: true
        content:
          multipart/form-data:
            schema:
              type: object
              required: [request, image]
              properties:
                request:
                  type: object
                  required: [board, size]
                  properties:
                    board: {type: string, enum: [chessboard, apriltag_grid, circles_grid, asymmetric_circles_grid, charuco], description: "size is inner corners (chessboard), tags (apriltag_grid), circles per row and rows (circle grids) or squares (charuco)"}
                    size: {type: array, items: {type: integer}, minItems: 2, maxItems: 2}
                    square_m: {type: number, description: "chessboard and charuco square side"}
                    tag_size_m: {type: number}
                    pitch_m: {type: number}
                    family: {type: string}
                    spacing_m: {type: number, description: "circle grids: centre spacing (asymmetric: between rows, half the spacing within a row)"}
                    marker_m: {type: number, description: "charuco: marker side, smaller than square_m"}
                    dictionary: {type: string, description: "charuco: an OpenCV predefined dictionary, e.g. DICT_5X5_100 (the default)"}
                    fix_aspect_ratio: {type: boolean}
                    zero_tangent: {type: boolean}
                    fix_k3: {type: boolean}
                    rational: {type: boolean}
                    write: {type: boolean}
                    force: {type: boolean}
                image: {type: array, items: {type: string, format: binary}}
            example: {request: {board: chessboard, size: [9, 6], square_m: 0.025, fix_aspect_ratio: true}}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The calibration, its per-view errors, rejected and unreadable views.
          content:
            application/json:
              schema:
                type: object
                required: [rms_px, camera_matrix, distortion, std_dev, per_view, rejected, coverage, warnings, unreadable, written]
                properties:
                  rms_px: {type: number}
                  camera_matrix: {type: array, items: {type: array, items: {type: number}}}
                  distortion: {type: array, items: {type: number}}
                  std_dev: {type: array, items: {type: number}}
                  per_view: {type: array}
                  rejected: {type: array}
                  coverage: {type: number}
                  coverage_grid: {type: array, items: {type: array, items: {type: integer}}, description: "Corners of the used views per cell of an 8×6 grid over the image (6 rows of 8, top row first): the coverage as a heat map."}
                  warnings: {type: array, items: {type: string}}
                  unreadable: {type: array}
                  written: {type: [string, "null"]}
              example: {rms_px: 0.41, camera_matrix: [[536.1, 0, 342.4], [0, 536.1, 235.6], [0, 0, 1]], distortion: [-0.27, 0.02, 0, 0, 0.1], per_view: [], rejected: [], coverage: 0.8, coverage_grid: [[0, 1, 2, 3, 3, 2, 1, 0], [1, 2, 3, 4, 4, 3, 2, 1], [2, 3, 4, 5, 5, 4, 3, 2], [2, 3, 4, 5, 5, 4, 3, 2], [1, 2, 3, 4, 4, 3, 2, 1], [0, 1, 2, 3, 3, 2, 1, 0]], warnings: [], unreadable: [], written: null}
  /v1/calibrate/hand-eye:
    post:
      operationId: calibrateHandEye
      summary: Hand-eye calibration from robot/target pose samples (bearer token when configured)
      security:
        - {}
        - bearer: []
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              required: [mode, samples]
              properties:
                mode: {type: string, enum: [eye-in-hand, eye-to-hand]}
                robot: {type: [string, "null"], description: "A shipped robot name for samples given as joints (default: the cell's robot); unknown → 400 UNKNOWN_ROBOT."}
                samples:
                  type: array
                  items:
                    type: object
                    required: [camera_from_target]
                    properties:
                      base_from_flange: {type: [array, "null"], items: {type: array, items: {type: number}}}
                      joints_deg: {type: [array, "null"], items: {type: number}}
                      camera_from_target: {type: array, items: {type: array, items: {type: number}}}
                      position_sigma_m: {type: [number, "null"], description: "The target pose's σ as a tag detection reports it (RMS length of the position error, m); with rotation_sigma_rad, or neither. Absent: estimated from the residuals."}
                      rotation_sigma_rad: {type: [number, "null"], description: "RMS length of the target's rotation error (rad)."}
                      target_points_m: {type: [array, "null"], description: "The target's points (m, target frame), pairwise with image_points_px (4 to 1000): the sample is then refined on its reprojection error through the cell's camera.", items: {type: array, items: {type: number}}}
                      image_points_px: {type: [array, "null"], items: {type: array, items: {type: number}}}
            example: {mode: eye-in-hand, samples: [{joints_deg: [0, 10, -20, 0, 60, 0], camera_from_target: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.4], [0, 0, 0, 1]]}]}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The calibration and its quality.
          content:
            application/json:
              schema:
                type: object
                required: [mode, matrix, method, methods, per_sample, closed_form_method, expected_error_mm, expected_error_deg, uncertainty]
                properties:
                  method: {type: string, description: "joint_ml (the joint maximum-likelihood refinement of both unknowns) or, when it was degenerate, the best closed-form method."}
                  closed_form_method: {type: string, description: "The closed-form method with the smallest scatter (the refinement's start); every method is in `methods`, the refinement as joint_ml."}
                  expected_error_mm: {type: number, description: "RMS length of the result's translation error: √trace of the covariance's translation block."}
                  expected_error_deg: {type: number}
                  uncertainty:
                    type: [object, "null"]
                    description: "The refinement's covariance, in the convention of the cell's mounting.*_covariance keys (README: How σ is built)."
                    properties:
                      covariance: {type: array, description: "6×6 over (ωx, ωy, ωz, vx, vy, vz), rad² and m²", items: {type: array, items: {type: number}}}
                      sigma_rotation_deg: {type: array, items: {type: number}}
                      sigma_translation_mm: {type: array, items: {type: number}}
                      target_matrix: {type: array, items: {type: array, items: {type: number}}}
                      image_point_sigma_px: {type: [number, "null"]}
                      samples_on_points: {type: integer}
                      measurement_sigma_mm: {type: number}
                      measurement_sigma_deg: {type: number}
                      measurement_sigma_estimated: {type: boolean}
                      reduced_chi2: {type: number}
                      downweighted_samples: {type: array, items: {type: integer}}
              example: {mode: eye-in-hand, method: daniilidis, matrix: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.1], [0, 0, 0, 1]], disagreement_mm: 0.5}
        "400":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "401":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "422":
          description: Degenerate sample set (too few, pure translation, one rotation axis).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/calibrations:
    get:
      operationId: calibrations
      summary: The cell's camera file, the camera the service loaded, and the kept versions (newest first; bearer token when configured)
      security:
        - {}
        - bearer: []
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: Current file, loaded camera, versions (each with image size, intrinsics, RMS and whether it fits the cell).
          content:
            application/json:
              schema:
                type: object
                required: [current, versions, keep_versions, loaded]
                properties:
                  current: {$ref: "#/components/schemas/CalibrationFile"}
                  loaded: {$ref: "#/components/schemas/CalibrationFile"}
                  versions: {type: array, items: {$ref: "#/components/schemas/CalibrationFile"}}
                  keep_versions: {type: integer}
              example: {current: {file: ../cameras/demo_1280x720.yaml, version: null, replaced_utc: null, width_px: 1280, height_px: 720, fx_px: 900.0, fy_px: 900.0, cx_px: 640.0, cy_px: 360.0, rms_px: 0.21, fits_cell: true, unreadable: null}, versions: [{file: ../cameras/demo_1280x720.20261215T140312.yaml, version: demo_1280x720.20261215T140312.yaml, replaced_utc: "2026-12-15T14:03:12Z", width_px: 1280, height_px: 720, fx_px: 899.2, fy_px: 899.2, cx_px: 641.0, cy_px: 359.5, rms_px: 0.25, fits_cell: true, unreadable: null}], keep_versions: 10}
  /v1/calibrations/restore:
    post:
      operationId: restoreCalibration
      summary: Put a kept version back as the cell's camera file (the current file kept as a version); a write, so a token is required
      security:
        - {}
        - bearer: []
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              required: [version]
              additionalProperties: false
              properties:
                version: {type: string, description: "A version name from GET /v1/calibrations (a file name, no path)."}
            example: {version: demo_1280x720.20261215T140312.yaml}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The new listing. The running service keeps the camera it loaded until restarted.
          content:
            application/json:
              schema: {type: object, required: [current, versions]}
              example: {current: {file: ../cameras/demo_1280x720.yaml, fits_cell: true}, versions: [], keep_versions: 10}
        "403":
          description: WRITES_DISABLED (no token configured and unauthenticated writes not allowed).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "404":
          description: NOT_FOUND (no such version).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "409":
          description: CALIBRATION_NOT_WRITTEN (the version is for another image size, or not a camera file).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/cameras:
    get:
      operationId: cameras
      summary: The cell's camera sources and their state (bearer token when configured)
      security:
        - {}
        - bearer: []
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: Each camera of `[[cameras]]`, in the cell's order.
          content:
            application/json:
              schema: {type: object, required: [cameras]}
              example: {cameras: [{id: demo, source: folder, connected: true, frames_total: 12, errors_total: 0, last_error: null, last_seq: 12, last_frame_age_ms: 130.5, keep: 4, max_frame_age_ms: null, frames_kept: 4, bytes_kept: 1696472}]}
  /v1/cameras/{id}/frame:
    parameters:
      - {name: id, in: path, required: true, schema: {type: string}, example: station}
    put:
      operationId: pushFrame
      summary: A frame for a push camera (any image body the image routes take; its header is checked)
      security:
        - {}
        - bearer: []
      requestBody:
        required: true
        content:
          image/png:
            schema: {type: string, format: binary}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The stored frame.
          content:
            application/json:
              schema: {type: object, required: [camera, seq]}
              example: {camera: station, seq: 1, width_px: 1280, height_px: 720, bytes: 424118, received_unix_ms: 1797330000000}
        "400":
          description: Not an image (BAD_ARGUMENT), or not a push camera.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "404":
          description: UNKNOWN_CAMERA.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
    get:
      operationId: latestFrame
      summary: What the camera sees now, as PNG (its latest frame, whatever its age), optionally with the part analysis drawn on it
      security:
        - {}
        - bearer: []
      parameters:
        - {name: overlay, in: query, required: false, schema: {type: string, enum: ["0", "1", "true", "false"]}, description: "1: contours, centroids, principal axes and labels of the part analysis drawn on the frame"}
        - {name: current_deg, in: query, required: false, schema: {type: string}, description: "eye-in-hand cells: joints at capture (places the work plane for the overlay)"}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The latest frame; headers x-frame-camera, x-frame-seq and x-frame-age-ms.
          content:
            image/png:
              schema: {type: string, format: binary}
        "404":
          description: UNKNOWN_CAMERA.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "503":
          description: NO_FRAME (nothing delivered yet).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/plc/pick:
    post:
      operationId: plcPick
      summary: A pick for a cell PLC, from a camera's frame; a flat, fixed-order answer of at most 254 bytes
      description: >-
        The fields come from a JSON object body whatever the Content-Type says (text/html from a Beckhoff
        client is fine), from a form body (seq=1&camera=demo), or from the query string: `seq` (1-65535,
        required), `camera` (default the cell's first camera), `target` (tag:ID or a part name), `current_deg`,
        and `fresh` (0/1: wait for a newer frame than the latest, triggered capture). Every answer is HTTP 200
        with the flat body (`st` 0 = OK, else the numeric code of the error table; 401 is the one exception,
        with WWW-Authenticate Basic). A repeated seq returns the first answer byte for byte; a new seq while
        one runs is st 65 BUSY. With a token, the key may also come as X-API-Key, ?key= or Basic auth
        (password = token). Keys of the flat answer: see the README.
      security:
        - {}
        - bearer: []
      parameters:
        - {name: seq, in: query, required: false, schema: {}, description: "1-65535", example: "1"}
        - {name: camera, in: query, required: false, schema: {}, example: demo}
        - {name: target, in: query, required: false, schema: {}}
        - {name: current_deg, in: query, required: false, schema: {}}
        - {name: key, in: query, required: false, schema: {}, description: "the API key (the service token)"}
      requestBody:
        required: false
        content:
          application/json:
            schema: {}
            example: {seq: 1, camera: demo}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The flat answer (OK or not; `st` says which).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/PlcAnswer"}
              example: {st: 0, seq: 1, j1: -0.53, j2: 30.48, j3: 12.32, j4: 0.0, j5: 47.2, j6: -0.53, x: 350.12, y: -3.2, z: 40.02, q1: 0.0, q2: 0.0, q3: 1.0, q4: 0.0, ap: 50, gw: 42.5, gf: 61, gv: 110, fa: 130, nc: 3, ms: 12, m: ""}
  /v1/plc/result:
    get:
      operationId: plcResult
      summary: The stored answer of a seq, byte for byte (st BUSY while it runs, NOT_FOUND when not kept)
      security:
        - {}
        - bearer: []
      parameters:
        - {name: seq, in: query, required: false, schema: {}, example: "1"}
        - {name: camera, in: query, required: false, schema: {type: string}, description: "the camera whose answer (default: the cell's first)"}
        - {name: key, in: query, required: false, schema: {}}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The flat answer.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/PlcAnswer"}
  /v1/plc/status:
    get:
      operationId: plcStatus
      summary: Ready (state 0), busy (1) or error (2), the last answered seq and its st, the longest answer's bytes
      security:
        - {}
        - bearer: []
      parameters:
        - {name: key, in: query, required: false, schema: {}}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: Flat status.
          content:
            application/json:
              schema:
                type: object
                required: [st, state, seq, last, bytes, m]
                properties:
                  st: {type: integer}
                  state: {type: integer, enum: [0, 1, 2]}
                  seq: {type: integer}
                  last: {type: integer}
                  bytes: {type: integer}
                  m: {type: string}
              example: {st: 0, state: 0, seq: 12, last: 0, bytes: 254, m: ready}
  /v1/journal:
    get:
      operationId: journal
      summary: Journaled pick answers (serve --journal), oldest first
      description: >-
        One row per answer of /v1/pick, the PLC route and Modbus: time, route, seq, camera and frame, image hash,
        the request, the hashes of every cell file, status, target, σ, time, and the answer as it was sent
        (`answer`: the JSON, or the PLC's flat answer). Token-guarded when a token is set. 404 NOT_FOUND when the
        service keeps no journal; 503 JOURNAL_DOWN when its database cannot answer now. `since` / `until`: unix ms
        or an RFC 3339 UTC time. Every cell's rows in the journal (a PostgreSQL journal holds the plant's), or
        `cell`'s only. A page stops at 8 MiB of JSON (`count` says how many rows came; ask again from
        `last_time_ms`), and at most two pages are made at once (503 OVERLOADED when one cannot start
        within the request time limit).
      parameters:
        - {name: since, in: query, required: false, schema: {type: string}}
        - {name: cell, in: query, required: false, schema: {type: string}, description: "Only this cell's rows (its serve --cell-name, else its cell file's name without .toml)."}
        - {name: until, in: query, required: false, schema: {type: string}}
        - {name: status, in: query, required: false, schema: {type: string}}
        - {name: route, in: query, required: false, schema: {type: string, enum: [pick, plc, modbus, batch]}}
        - {name: limit, in: query, required: false, schema: {type: integer, minimum: 1, maximum: 1000}}
      responses:
        default: {$ref: "#/components/responses/Error"}
        "200":
          description: The rows.
          content:
            application/json:
              schema:
                type: object
                required: [count, rows, last_time_ms]
                properties:
                  count: {type: integer}
                  last_time_ms: {type: [integer, "null"]}
                  rows:
                    type: array
                    items:
                      type: object
                      required: [id, cell, time_ms, route, seq, camera, frame_id, image_hash, request, config_hash, config_files, status, target, position_sigma_m, total_ms, answer, has_image]
              example: {count: 1, last_time_ms: 1797516180000, rows: [{id: 1, cell: demo, time_ms: 1797516180000, route: plc, seq: 41, camera: table, frame_id: 3, image_hash: 0123456789abcdef, request: {seq: 41}, config_hash: 7f065e1e4c16c474, config_files: [[demo.toml, 0123456789abcdef]], status: OK, target: null, position_sigma_m: null, total_ms: 12.0, answer: {st: 0, seq: 41}, has_image: false}]}
        "400":
          description: Error (see the error table).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
        "404":
          description: The service keeps no journal.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
components:
  responses:
    Error:
      description: Any other status is an error with the common shape (see the error table).
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
  schemas:
    PlcAnswer:
      type: object
      description: >-
        Flat PLC answer, keys in this order: st, seq, j1..jN (deg; prismatic mm), x, y, z (mm), the orientation
        (ABB q1..q4; KUKA a, b, c; FANUC w, p, r; UR rx, ry, rz), ap (approach mm), gw (mm), gf (N), gv (mm/s),
        fa (frame age ms), nc (candidates), ms, m (message: "" or the code's name).
      required: [st, seq, ap, gw, gf, gv, fa, nc, ms, m]
      properties:
        st: {type: integer}
        seq: {type: integer}
        m: {type: string}
      additionalProperties: {type: number}
    CalibrationFile:
      type: object
      required: [file, fits_cell]
      properties:
        file: {type: string, description: As the cell names it (relative to the cell's folder).}
        version: {type: [string, "null"]}
        replaced_utc: {type: [string, "null"]}
        width_px: {type: [integer, "null"]}
        height_px: {type: [integer, "null"]}
        fx_px: {type: [number, "null"]}
        fy_px: {type: [number, "null"]}
        cx_px: {type: [number, "null"]}
        cy_px: {type: [number, "null"]}
        rms_px: {type: [number, "null"]}
        fits_cell: {type: boolean}
        unreadable: {type: [string, "null"]}
    Health:
      type: object
      required: [status, version]
      properties:
        status: {type: string, enum: [ok]}
        version: {type: string}
    PickRequest:
      type: object
      description: null is the same as an absent field.
      properties:
        current_deg:
          description: Current joints in degrees (prismatic joints in m); a list or "a,b,c,…".
          type: [array, string, "null"]
          items: {type: number}
        target:
          description: A part name, "tag:ID" (ID a decimal u32, nothing around it; anything else is 400 BAD_ARGUMENT), or absent for the best target.
          type: [string, "null"]
        camera:
          description: A camera of the cell (see the camera query parameter).
          type: [string, "null"]
    PickPlan:
      type: object
      required: [status, alternatives, warnings, timings_ms, config_hash]
      properties:
        status: {type: string, enum: [OK, NO_TARGET, UNKNOWN_TARGET, OUTSIDE_WORKSPACE, UNREACHABLE, OUTSIDE_JOINT_LIMITS, TOO_UNCERTAIN, AMBIGUOUS_POSE, DAMAGED_IMAGE, TOUCHING_PARTS]}
        target: {type: [object, "null"]}
        alternatives: {type: array}
        frames: {type: [object, "null"]}
        grasp: {type: [object, "null"]}
        pregrasp: {type: [object, "null"]}
        gripper: {type: [object, "null"]}
        position_sigma_m: {type: [number, "null"], description: "The grasp TCP's total σ: RMS length of its position error (m), vision, intrinsics and extrinsics together. TOO_UNCERTAIN gates on it."}
        rotation_sigma_rad: {type: [number, "null"]}
        uncertainty:
          type: [object, "null"]
          description: "The σ budget of the grasp TCP in the robot base (README: How σ is built); null without a grasp pose."
          required: [position_sigma_xyz_m, rotation_sigma_xyz_rad, position_covariance_m2, vision, intrinsics, extrinsics, dominant]
          properties:
            position_sigma_xyz_m: {type: array, items: {type: number}}
            rotation_sigma_xyz_rad: {type: array, items: {type: number}}
            position_covariance_m2: {type: array, items: {type: array, items: {type: number}}}
            vision: {$ref: "#/components/schemas/SigmaTerm"}
            intrinsics: {$ref: "#/components/schemas/SigmaTerm"}
            extrinsics: {$ref: "#/components/schemas/SigmaTerm"}
            dominant: {type: string, enum: [vision, intrinsics, extrinsics]}
        warnings: {type: array, items: {type: string}}
        timings_ms: {$ref: "#/components/schemas/StageTimings"}
        config_hash: {type: string}
        overlay:
          type: object
          description: "Only with `overlay=1`. Pixels in the OpenCV convention ((0, 0) is the first pixel's centre)."
          required: [width_px, height_px, blobs, tags, target]
          properties:
            width_px: {type: integer}
            height_px: {type: integer}
            blobs: {type: array, items: {type: object, required: [contour_px, centroid_px, axis_px, direction_ambiguous, verdict, reason, part, confidence]}}
            tags: {type: array, items: {type: object, required: [id, corners_px, center_px, axes, ambiguous]}}
            target: {type: [object, "null"], required: [blob, tag_id, axes, grasp_px, pregrasp_px]}
    SigmaTerm:
      type: object
      required: [position_sigma_m, rotation_sigma_rad, stated]
      properties:
        position_sigma_m: {type: number}
        rotation_sigma_rad: {type: number}
        stated: {type: boolean, description: "false: the cell's files do not state this term (counted as zero)."}
    StageTimings:
      type: object
      description: Wall time of each stage (ms); timing fields are the only non-deterministic output.
      required: [decode, tags, parts, tag_poses, plan, total]
      properties:
        decode: {type: number}
        tags: {type: number}
        parts: {type: number}
        tag_poses: {type: number}
        plan: {type: number}
        total: {type: number}
    Error:
      type: object
      required: [error]
      properties:
        error:
          type: object
          required: [code, numeric_code, message]
          properties:
            code: {type: string, enum: [BAD_JSON, NOT_FINITE, BAD_JOINTS, BAD_MATRIX, BAD_ARGUMENT, CORRUPT_IMAGE, TRUNCATED_IMAGE, EMPTY_IMAGE, ZERO_SIZE_IMAGE, IMAGE_SIZE_MISMATCH, CURRENT_REQUIRED, BAD_INPUT, BAD_CONFIG, UNKNOWN_ROBOT, UNKNOWN_TAG_FAMILY, UNKNOWN_BOARD, MALFORMED_REQUEST, UNAUTHORIZED, NOT_FOUND, METHOD_NOT_ALLOWED, WRITES_DISABLED, BODY_TIMEOUT, URI_TOO_LONG, TOO_MANY_ATTEMPTS, HEADERS_TOO_LARGE, FORBIDDEN_ORIGIN, UNKNOWN_CAMERA, CALIBRATION_NOT_WRITTEN, IMAGE_TOO_LARGE, BODY_TOO_LARGE, UNSUPPORTED_IMAGE, UNSUPPORTED_MEDIA_TYPE, UNREACHABLE, NO_TARGET, UNKNOWN_TARGET, OUTSIDE_WORKSPACE, OUTSIDE_JOINT_LIMITS, TOO_UNCERTAIN, AMBIGUOUS_POSE, PART_TOO_WIDE, TOUCHING_PARTS, DEGENERATE_SAMPLES, TOO_FEW_VIEWS, UNANALYSABLE_IMAGE, DAMAGED_IMAGE, TOO_FEW_SAMPLES, PURE_TRANSLATION, SINGLE_ROTATION_AXIS, OVERLOADED, TIMEOUT, NO_FRAME, STALE_FRAME, CAMERA_DOWN, BUSY, SEQ_REUSED, JOURNAL_DOWN, NOT_CONFIGURED, INTERNAL]}
            numeric_code: {type: integer}
            message: {type: string}
            details: {}
