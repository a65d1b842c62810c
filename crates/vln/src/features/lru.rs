//! A small bounded least-recently-used map, enough for the feature caches.
//!
//! Recency is a monotonically increasing stamp per entry; eviction scans for
//! the smallest stamp. The scan is O(capacity) but runs only on insertion of a
//! new key into a full cache, and a feature read (decompressing ~100 KB)
//! dwarfs it for the capacities used here (hundreds to a few thousand).

use std::collections::HashMap;
use std::hash::Hash;
use std::sync::{Arc, Mutex, MutexGuard};

pub struct Lru<K, V> {
    capacity: usize,
    tick: u64,
    map: HashMap<K, (u64, V)>,
}

impl<K: Eq + Hash + Clone, V: Clone> Lru<K, V> {
    /// A capacity of zero disables caching (every `get` misses).
    pub fn new(capacity: usize) -> Self {
        Lru {
            capacity,
            tick: 0,
            map: HashMap::new(),
        }
    }

    pub fn get(&mut self, key: &K) -> Option<V> {
        self.tick += 1;
        let tick = self.tick;
        self.map.get_mut(key).map(|(stamp, v)| {
            *stamp = tick;
            v.clone()
        })
    }

    pub fn insert(&mut self, key: K, value: V) {
        if self.capacity == 0 {
            return;
        }
        self.tick += 1;
        if !self.map.contains_key(&key) && self.map.len() >= self.capacity {
            if let Some(oldest) = self
                .map
                .iter()
                .min_by_key(|(_, (s, _))| *s)
                .map(|(k, _)| k.clone())
            {
                self.map.remove(&oldest);
            }
        }
        self.map.insert(key, (self.tick, value));
    }

    pub fn len(&self) -> usize {
        self.map.len()
    }
}

/// The feature stores' cache: decoded values by dataset key, behind a mutex.
/// Values are decoded outside the lock, so concurrent misses do not
/// serialise on decompression.
pub struct SharedCache<T>(Mutex<Lru<String, Arc<T>>>);

impl<T> SharedCache<T> {
    pub fn new(capacity: usize) -> Self {
        SharedCache(Mutex::new(Lru::new(capacity)))
    }

    /// The cached value for `key`, or `load()`'s, which is then cached.
    pub fn get_or_load<E>(
        &self,
        key: &str,
        load: impl FnOnce() -> Result<T, E>,
    ) -> Result<Arc<T>, E> {
        if let Some(hit) = self.lock().get(&key.to_string()) {
            return Ok(hit);
        }
        let item = Arc::new(load()?);
        self.lock().insert(key.to_string(), item.clone());
        Ok(item)
    }

    pub fn len(&self) -> usize {
        self.lock().len()
    }

    fn lock(&self) -> MutexGuard<'_, Lru<String, Arc<T>>> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evicts_least_recently_used() {
        let mut c = Lru::new(2);
        c.insert("a", 1);
        c.insert("b", 2);
        assert_eq!(c.get(&"a"), Some(1)); // b is now the oldest
        c.insert("c", 3);
        assert_eq!(c.get(&"b"), None);
        assert_eq!(c.get(&"a"), Some(1));
        assert_eq!(c.get(&"c"), Some(3));
        assert_eq!(c.len(), 2);
    }

    #[test]
    fn zero_capacity_caches_nothing() {
        let mut c = Lru::new(0);
        c.insert(1, 1);
        assert_eq!(c.len(), 0);
        assert_eq!(c.get(&1), None);
    }
}
