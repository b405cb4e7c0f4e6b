"""The nets this package knows, by name and input shape: importable without torch (the CLI's
checks and the scenario's validation need them before any worker starts)."""

NET_NAMES = ("lenet", "alexnet", "vgg16")
INPUT_SHAPES = {"lenet": (3, 32, 32), "alexnet": (3, 227, 227), "vgg16": (3, 224, 224)}
