// The values a forward projection samples: the volume itself, or the image
// a pass made of it first: the interpolation prefilter's coefficients
// (FORWARD_FROM_COEFFICIENTS variants) or the PSF-blurred volume C l
// (PSF, glsl/psf.comp; DESIGN section 12), both held in the
// coefficients image.
#ifndef VKEM_PROJECTED_GLSL
#define VKEM_PROJECTED_GLSL

#include "bindings.glsl"

#ifdef FORWARD_FROM_COEFFICIENTS
layout(set = 0, binding = BINDING_COEFFICIENTS, r32f) uniform readonly image3D coefficients;

float projected_value(ivec3 t) { return imageLoad(coefficients, t).x; }
#else
layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D volume;
layout(set = 0, binding = BINDING_COEFFICIENTS, r32f) uniform readonly image3D blurred;

// A specialisation constant: the pipeline holds one of the two loads.
float projected_value(ivec3 t) {
    return PSF ? imageLoad(blurred, t).x : imageLoad(volume, t).x;
}
#endif

#endif
