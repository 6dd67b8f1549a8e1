//! NumPy arguments of `_core`'s functions taken by name: a wrong dtype, rank, shape or memory
//! order, a read-only output or two arguments sharing one array is an error naming the
//! argument, never a panic or a silent misread (a Fortran-ordered array is contiguous too,
//! but not in the row-major order the MDP reads).

use numpy::{
    Element, PyArray, PyArrayMethods, PyReadonlyArray, PyReadwriteArray, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

/// `obj` as a C-ordered array of `T` whose shape is `shape` (`None`: any extent), or an error
/// naming `name`.
fn typed<'py, T: Element, D: numpy::ndarray::Dimension>(
    name: &str,
    obj: &Bound<'py, PyAny>,
    shape: &[Option<usize>],
) -> PyResult<Bound<'py, PyArray<T, D>>> {
    let want = describe::<T>(obj.py(), shape);
    let Ok(untyped) = obj.cast::<PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected a NumPy array ({want}), got {}",
            obj.get_type().name()?
        )));
    };
    let got = format!("{} of shape {:?}", untyped.dtype(), untyped.shape());
    let fits = untyped.ndim() == shape.len()
        && untyped
            .shape()
            .iter()
            .zip(shape)
            .all(|(&n, want)| want.is_none_or(|w| w == n));
    let Ok(array) = obj.cast::<PyArray<T, D>>() else {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected {want}, got {got}"
        )));
    };
    if !fits {
        return Err(PyValueError::new_err(format!(
            "{name}: expected {want}, got {got}"
        )));
    }
    if !array.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "{name}: not C-contiguous (row-major); pass numpy.ascontiguousarray({name})"
        )));
    }
    Ok(array.clone())
}

/// "a C-contiguous float64 array of shape (3, 6)", with `n` for an open extent.
fn describe<T: Element>(py: Python<'_>, shape: &[Option<usize>]) -> String {
    let dims: Vec<String> = shape
        .iter()
        .map(|d| d.map_or_else(|| "n".to_owned(), |d| d.to_string()))
        .collect();
    let dtype = T::get_dtype(py).to_string();
    let shape = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    format!("a C-contiguous {dtype} array of shape {shape}")
}

/// The borrow's refusal named: an output NumPy marks read-only, or an array passed as two
/// arguments at once (one of them written).
fn borrow_error(name: &str, e: numpy::BorrowError) -> PyErr {
    match e {
        numpy::BorrowError::NotWriteable => {
            PyValueError::new_err(format!("{name}: the array is read-only; it is written to"))
        }
        numpy::BorrowError::AlreadyBorrowed => PyValueError::new_err(format!(
            "{name}: shares its memory with another argument; each output needs its own array"
        )),
        other => PyValueError::new_err(format!("{name}: {other}")),
    }
}

/// An input array, read only.
pub(crate) fn input<'py, T: Element, D: numpy::ndarray::Dimension>(
    name: &str,
    obj: &Bound<'py, PyAny>,
    shape: &[Option<usize>],
) -> PyResult<PyReadonlyArray<'py, T, D>> {
    typed::<T, D>(name, obj, shape)?
        .try_readonly()
        .map_err(|e| borrow_error(name, e))
}

/// An output array, written in place.
pub(crate) fn output<'py, T: Element, D: numpy::ndarray::Dimension>(
    name: &str,
    obj: &Bound<'py, PyAny>,
    shape: &[Option<usize>],
) -> PyResult<PyReadwriteArray<'py, T, D>> {
    typed::<T, D>(name, obj, shape)?
        .try_readwrite()
        .map_err(|e| borrow_error(name, e))
}
