//! gRPC protocol of capture (`proto/capture/*/v1`).
