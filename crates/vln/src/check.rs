//! Dataset-folder validation behind `cosmo data check`.
//!
//! # Dataset folder layout (DUET-like)
//!
//! ```text
//! DIR/
//!   connectivity/
//!     scans.txt                          one scan id per line
//!     <scan>_connectivity.json           Matterport3D navigation graph
//!   R2R/
//!     R2R_{train,val_seen,val_unseen,test}.json        raw R2R, or
//!     R2R_{train,val_seen,val_unseen,test}_enc.json    DUET's variant (instr_encodings)
//!   REVERIE/
//!     REVERIE_{train,val_seen,val_unseen,test}.json    REVERIE v2
//!     BBox/<scan>_<vp>.json              per-viewpoint object boxes, and/or
//!     BBoxes.json                        DUET's merged boxes keyed "<scan>_<vp>"
//!   features/
//!     views.hdf5                         view features: dataset "<scan>_<vp>",
//!                                        (36, 768) or (36, 1768) f32/f64
//!     objects.hdf5                       REVERIE object features: dataset
//!                                        "<scan>_<vp>", (n_obj, 768[+1000]),
//!                                        attrs directions, sizes, bboxes, obj_ids
//! ```
//!
//! DUET's own feature file names are accepted when `views.hdf5` /
//! `objects.hdf5` are absent: `pth_vit_base_patch16_224_imagenet.hdf5` (views)
//! and `obj.avg.top3.min80_vit_base_patch16_224_imagenet.hdf5` (objects).
//! A split file that is absent is reported, not fatal: a folder may hold only
//! the splits a run needs.
