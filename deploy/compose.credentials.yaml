# Broker access control for deploy/compose.yaml: each service gets only its own password as a compose
# secret (/run/secrets/<user>.password, FGC_BROKER__CREDENTIALS_DIR=/run/secrets), the broker its hashed
# password file and ACL; nothing is baked into an image. Used on top of compose.yaml:
#   docker compose -f deploy/compose.yaml -f deploy/compose.credentials.yaml --profile sim up
# (the make targets add it by themselves once run/credentials/ exists).
# The files come from `make credentials` (run/credentials/, run/mosquitto/); compose mounts secrets as they
# are on the host, so deploy/scripts/compose-secrets.sh first copies them to run/compose-secrets/ owned by
# the containers' users (uid 10001 for the services, 10002 for the broker), mode 0400.
x-creds: &creds
  FGC_BROKER__CREDENTIALS_DIR: /run/secrets

services:
  broker:
    environment:
      FGC_BROKER_PASSWORD_FILE: /run/secrets/mosquitto.passwd
      FGC_BROKER_ACL_FILE: /run/secrets/mosquitto.acl
      # the health check's MQTT round trip reads $SYS as the read-only role
      FGC_BROKER_HEALTH_USER: viewer
      FGC_BROKER_HEALTH_PASSWORD_FILE: /run/secrets/broker-health.password
    secrets: [mosquitto.passwd, mosquitto.acl, broker-health.password]
  recorder:
    environment: *creds
    secrets: [recorder.password]
  scheduler:
    environment: *creds
    secrets: [scheduler.password]
  encoder-worker:
    environment:
      <<: *creds
      FGC_BROKER__USERNAME: encoder_worker # one user for every replica (client ids differ by instance)
    secrets: [encoder_worker.password]
  camera-service:
    environment: *creds
    secrets: [camera_service.password]
  dashboard:
    environment: *creds
    secrets: [viewer.password, operator.password]
  motor-gateway:
    environment: *creds
    secrets: [motor_gateway.password]
  motor-gateway-rig:
    environment: *creds
    secrets: [motor_gateway.password]

secrets:
  mosquitto.passwd: { file: ../run/compose-secrets/mosquitto.passwd }
  mosquitto.acl: { file: ../run/compose-secrets/mosquitto.acl }
  broker-health.password: { file: ../run/compose-secrets/broker-health.password } # the viewer's, for the broker
  viewer.password: { file: ../run/compose-secrets/viewer.password }
  operator.password: { file: ../run/compose-secrets/operator.password }
  recorder.password: { file: ../run/compose-secrets/recorder.password }
  scheduler.password: { file: ../run/compose-secrets/scheduler.password }
  encoder_worker.password: { file: ../run/compose-secrets/encoder_worker.password }
  camera_service.password: { file: ../run/compose-secrets/camera_service.password }
  motor_gateway.password: { file: ../run/compose-secrets/motor_gateway.password }
