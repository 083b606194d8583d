//! The one table of error codes: each code's stable string, its HTTP status and the numeric code PLCs
//! read. Every area's error type maps its variants to an [`ErrorCode`]; the HTTP shell takes the
//! status from here, the CLI prints the string (exit 2). A code cannot exist without a status: the
//! table is the enum's definition. `README.md` and `openapi.yaml` are tested against [`ErrorCode::ALL`].

macro_rules! error_codes {
    ($( $(#[$doc:meta])* $variant:ident = ($name:literal, $status:literal, $numeric:literal), )+) => {
        /// A stable error code.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum ErrorCode {
            $( $(#[$doc])* $variant, )+
        }

        impl ErrorCode {
            /// Every code, in table order.
            pub const ALL: &'static [ErrorCode] = &[$(ErrorCode::$variant),+];

            /// The code as it appears on the wire (`"NO_TARGET"`).
            pub const fn as_str(self) -> &'static str {
                match self { $(ErrorCode::$variant => $name,)+ }
            }

            /// The HTTP status of an answer carrying this code.
            pub const fn http_status(self) -> u16 {
                match self { $(ErrorCode::$variant => $status,)+ }
            }

            /// The numeric code (for PLCs that cannot compare strings).
            pub const fn numeric(self) -> u32 {
                match self { $(ErrorCode::$variant => $numeric,)+ }
            }
        }
    };
}

error_codes! {
    /// The request body is not the JSON the route takes.
    BadJson = ("BAD_JSON", 400, 10),
    /// A number is NaN or infinite.
    NotFinite = ("NOT_FINITE", 400, 11),
    /// Joint values: wrong count, or outside the robot's limits.
    BadJoints = ("BAD_JOINTS", 400, 12),
    /// A 4×4 matrix that is not a rigid transform.
    BadMatrix = ("BAD_MATRIX", 400, 13),
    /// A query parameter, flag, multipart part or field is missing or malformed.
    BadArgument = ("BAD_ARGUMENT", 400, 14),
    CorruptImage = ("CORRUPT_IMAGE", 400, 15),
    TruncatedImage = ("TRUNCATED_IMAGE", 400, 16),
    EmptyImage = ("EMPTY_IMAGE", 400, 17),
    ZeroSizeImage = ("ZERO_SIZE_IMAGE", 400, 18),
    /// The image is not the size of the cell's camera.
    ImageSizeMismatch = ("IMAGE_SIZE_MISMATCH", 400, 19),
    /// Eye-in-hand picks need the current joint state.
    CurrentRequired = ("CURRENT_REQUIRED", 400, 20),
    /// Input that parses but cannot be used (e.g. views of different sizes).
    BadInput = ("BAD_INPUT", 400, 21),
    /// A configuration file (cell, robot, camera, parts, gripper, fuzzy rules) is invalid: file and key.
    BadConfig = ("BAD_CONFIG", 400, 22),
    /// A robot name that is neither a shipped robot nor a robot file.
    UnknownRobot = ("UNKNOWN_ROBOT", 400, 23),
    /// A tag family the detector does not know.
    UnknownTagFamily = ("UNKNOWN_TAG_FAMILY", 400, 24),
    /// A calibration board kind that does not exist.
    UnknownBoard = ("UNKNOWN_BOARD", 400, 25),
    /// The request is not parseable HTTP/1.1 (answered by the server loop itself).
    MalformedRequest = ("MALFORMED_REQUEST", 400, 26),
    /// Bearer token missing or wrong.
    Unauthorized = ("UNAUTHORIZED", 401, 70),
    NotFound = ("NOT_FOUND", 404, 71),
    /// The route exists, not with this method (the answer has an `Allow` header).
    MethodNotAllowed = ("METHOD_NOT_ALLOWED", 405, 73),
    /// Calibration writes need a configured token (or `serve --allow-unauthenticated-writes`).
    WritesDisabled = ("WRITES_DISABLED", 403, 74),
    /// The request body stopped arriving (nothing for `serve --body-timeout-s`): abandoned.
    BodyTimeout = ("BODY_TIMEOUT", 408, 75),
    /// The request target is longer than the server reads (64 KiB).
    UriTooLong = ("URI_TOO_LONG", 414, 76),
    /// Too many wrong keys from this client address: refused for a while without a comparison.
    TooManyAttempts = ("TOO_MANY_ATTEMPTS", 429, 68),
    /// The header section is larger than the server's read buffer, or has over 100 fields.
    HeadersTooLarge = ("HEADERS_TOO_LARGE", 431, 77),
    /// A request a browser was made to send from elsewhere: a `Host` that is not this service's
    /// (DNS rebinding) or a state-changing request from another `Origin` (CSRF).
    ForbiddenOrigin = ("FORBIDDEN_ORIGIN", 403, 79),
    /// No camera of that id in the cell's `[[cameras]]`.
    UnknownCamera = ("UNKNOWN_CAMERA", 404, 78),
    /// A calibration file was not replaced (a better one is there, or the write failed).
    CalibrationNotWritten = ("CALIBRATION_NOT_WRITTEN", 409, 72),
    ImageTooLarge = ("IMAGE_TOO_LARGE", 413, 30),
    BodyTooLarge = ("BODY_TOO_LARGE", 413, 31),
    UnsupportedImage = ("UNSUPPORTED_IMAGE", 415, 40),
    UnsupportedMediaType = ("UNSUPPORTED_MEDIA_TYPE", 415, 41),
    Unreachable = ("UNREACHABLE", 422, 50),
    NoTarget = ("NO_TARGET", 422, 51),
    UnknownTarget = ("UNKNOWN_TARGET", 422, 52),
    OutsideWorkspace = ("OUTSIDE_WORKSPACE", 422, 53),
    OutsideJointLimits = ("OUTSIDE_JOINT_LIMITS", 422, 54),
    TooUncertain = ("TOO_UNCERTAIN", 422, 55),
    AmbiguousPose = ("AMBIGUOUS_POSE", 422, 56),
    PartTooWide = ("PART_TOO_WIDE", 422, 57),
    /// The requested part (or, with no target, every candidate) is only in a blob of touching or
    /// overlapping parts that could not be split into recognisable parts: not picked at a guessed pose.
    TouchingParts = ("TOUCHING_PARTS", 422, 85),
    /// Hand-eye samples that cannot determine the transform (the reason is in `details`).
    DegenerateSamples = ("DEGENERATE_SAMPLES", 422, 58),
    TooFewViews = ("TOO_FEW_VIEWS", 422, 59),
    /// The frame is texture or noise, not parts on a table: too many edges, blobs or holes to analyse
    /// within the work budget (the limit and the measured value are in the message).
    UnanalysableImage = ("UNANALYSABLE_IMAGE", 422, 83),
    /// `vision.damaged_images = "warn"`: the image was analysed, but its data is damaged (the reason
    /// is in the warnings), so no motion is planned on it.
    DamagedImage = ("DAMAGED_IMAGE", 422, 84),
    /// Hand-eye: fewer samples than the methods need.
    TooFewSamples = ("TOO_FEW_SAMPLES", 422, 80),
    /// Hand-eye: the samples do not rotate.
    PureTranslation = ("PURE_TRANSLATION", 422, 81),
    /// Hand-eye: every rotation is about one axis.
    SingleRotationAxis = ("SINGLE_ROTATION_AXIS", 422, 82),
    /// Every worker is busy and the queue is full.
    Overloaded = ("OVERLOADED", 503, 60),
    Timeout = ("TIMEOUT", 504, 61),
    /// The camera has delivered no frame yet.
    NoFrame = ("NO_FRAME", 503, 62),
    /// The camera's latest frame is older than its `max_frame_age_ms`.
    StaleFrame = ("STALE_FRAME", 503, 63),
    /// The camera is not connected (the reason is in the message).
    CameraDown = ("CAMERA_DOWN", 503, 64),
    /// A PLC pick with a new `seq` while another one is running (retry it, or wait for the other).
    Busy = ("BUSY", 409, 65),
    /// A PLC pick with the `seq` of a recent answer but another request (camera, target, joints or
    /// `fresh`): refused, never answered with the old answer (PLC counters restart; see the README).
    SeqReused = ("SEQ_REUSED", 409, 67),
    /// The journal cannot answer a read now (its database is unreachable, busy or timed out).
    JournalDown = ("JOURNAL_DOWN", 503, 66),
    /// The route needs a part of the cell this cell does not have (e.g. a robot).
    NotConfigured = ("NOT_CONFIGURED", 500, 91),
    /// A fault of the service (logged with its cause).
    Internal = ("INTERNAL", 500, 90),
}

impl ErrorCode {
    /// The code named `s`, if any.
    pub fn parse(s: &str) -> Option<ErrorCode> {
        ErrorCode::ALL.iter().copied().find(|c| c.as_str() == s)
    }
}

impl PartialEq<&str> for ErrorCode {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
