"""Networks, training, evaluation and inference (torch; no rclpy).

- ``unet``        the UNet (ProxMaP's generator) and the PatchGAN discriminator
- ``variants``    ProxMaP and the paper's variants; the shared pre/post-processing
- ``checkpoint``  model files: state_dict + JSON config
- ``inference``   ``GridPredictor`` for one grid at a time (the predictor node uses it)
- ``training``    ``train()``: one function for every variant, CPU, CUDA or torchrun/DDP
- ``metrics``     the paper's evaluation cells, confusion matrices, P/R/F1, baseline fills
"""
