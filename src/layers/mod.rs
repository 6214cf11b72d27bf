//! Modules with named parameters, built only from differentiable ops (issue 4).
