openapi: 3.1.0
info:
  title: workcell
  version: 0.1.0
  description: >
    Vision-guided robot workcell service. This version serves liveness only; the pick, locate,
    kinematics and calibration operations are added with the pipeline.
servers:
  - url: http://127.0.0.1:8080
paths:
  /healthz:
    get:
      operationId: healthz
      summary: Liveness probe
      responses:
        "200":
          description: The process is up.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Health"
              example:
                status: ok
                version: 0.1.0
components:
  schemas:
    Health:
      type: object
      required: [status, version]
      properties:
        status:
          type: string
          enum: [ok]
        version:
          type: string
