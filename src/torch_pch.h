// Precompiled header for the LibTorch targets: the torch headers dominate build time.
#pragma once
#include <torch/torch.h>
