# Relights of the checked-in config (ocio_configs/make_configs.py); RGB triples are in each entry's space.
# blue_sky_to_yellow is the paper's section 7.2 example; cyan_gel_correction takes a light seen through
# a cyan gel (0.3, 0.9, 1.0) back to white.
- {name: D65_to_A_ACEScg, from: D65, to: A, space: ACEScg, method: bilinear}
- {name: A_to_D65_ACEScg, from: A, to: D65, space: ACEScg, method: bilinear}
- {name: D65_to_FL11_ACEScg, from: D65, to: FL11, space: ACEScg, method: bilinear}
- {name: FL11_to_D65_ACEScg, from: FL11, to: D65, space: ACEScg, method: bilinear}
- {name: blue_sky_to_yellow_ACEScg, from: [0.4, 0.9, 1.0], to: [1.0, 0.9, 0.1], space: ACEScg, method: bilinear}
- {name: cyan_gel_correction_ACEScg, from: [0.3, 0.9, 1.0], to: [1.0, 1.0, 1.0], space: ACEScg, method: bilinear}
- {name: D65_to_A_lin_rec709, from: D65, to: A, space: lin_rec709, method: bilinear}
- {name: A_to_D65_lin_rec709, from: A, to: D65, space: lin_rec709, method: bilinear}
- {name: D65_to_FL11_lin_rec709, from: D65, to: FL11, space: lin_rec709, method: bilinear}
- {name: FL11_to_D65_lin_rec709, from: FL11, to: D65, space: lin_rec709, method: bilinear}
- {name: blue_sky_to_yellow_lin_rec709, from: [0.4, 0.9, 1.0], to: [1.0, 0.9, 0.1], space: lin_rec709, method: bilinear}
- {name: cyan_gel_correction_lin_rec709, from: [0.3, 0.9, 1.0], to: [1.0, 1.0, 1.0], space: lin_rec709, method: bilinear}
