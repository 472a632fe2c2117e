/* float_math.h -- force-included (-include) into CasADi output in float builds:
 * maps the double math functions to their float versions so that a Cortex-M4F
 * build has no soft-double calls (see codegen/NOTES-embedded.md). */
#ifndef RTM_FLOAT_MATH_H
#define RTM_FLOAT_MATH_H
#include <math.h>
#define sin sinf
#define cos cosf
#define tan tanf
#define asin asinf
#define acos acosf
#define atan atanf
#define atan2 atan2f
#define sinh sinhf
#define cosh coshf
#define tanh tanhf
#define exp expf
#define log logf
#define sqrt sqrtf
#define fabs fabsf
#define pow powf
#define fmin fminf
#define fmax fmaxf
#define floor floorf
#define ceil ceilf
#define erf erff
#endif
