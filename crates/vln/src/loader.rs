//! Background data loading: a producer thread fills a bounded queue so the
//! network's step never waits on feature I/O or batch assembly.

use std::sync::mpsc::{sync_channel, Receiver};
use std::thread::JoinHandle;

/// Items of `source`, produced on a background thread at most `depth` ahead
/// of the consumer. Dropping the `Prefetch` stops the producer after its
/// current item.
pub struct Prefetch<T> {
    rx: Option<Receiver<T>>,
    handle: Option<JoinHandle<()>>,
}

impl<T: Send + 'static> Prefetch<T> {
    pub fn spawn<I>(depth: usize, source: I) -> Self
    where
        I: IntoIterator<Item = T> + Send + 'static,
    {
        let (tx, rx) = sync_channel(depth.max(1));
        let handle = std::thread::Builder::new()
            .name("vln-prefetch".into())
            .spawn(move || {
                for item in source {
                    if tx.send(item).is_err() {
                        return; // consumer gone
                    }
                }
            })
            .expect("spawn prefetch thread");
        Prefetch {
            rx: Some(rx),
            handle: Some(handle),
        }
    }
}

impl<T> Iterator for Prefetch<T> {
    type Item = T;

    fn next(&mut self) -> Option<T> {
        let item = self.rx.as_ref()?.recv().ok();
        if item.is_none() {
            // Producer finished; surface a panic in it rather than a short epoch.
            if let Some(h) = self.handle.take() {
                if let Err(p) = h.join() {
                    std::panic::resume_unwind(p);
                }
            }
        }
        item
    }
}

impl<T> Drop for Prefetch<T> {
    fn drop(&mut self) {
        self.rx.take(); // unblocks a producer waiting on a full queue
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
